//! Writes the exports that `scripts/ci-formats.sh` checks with independent readers: a synthetic
//! 31-joint humanoid take as BVH, motion JSON (with world positions) and MCAP.
//!
//! Usage: `cargo run -p formats --example ci_export -- OUT_DIR [FRAMES]`

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

/// Two calibrated cameras looking at the take, through the Pose2Sim TOML reader.
fn cameras() -> Vec<formats::calibration::Camera> {
    let toml = "[cam_01]\nname = \"front\"\nsize = [1920.0, 1080.0]\nmatrix = [[1400.0, 0.0, 960.0], [0.0, 1400.0, 540.0], [0.0, 0.0, 1.0]]\ndistortions = [-0.05, 0.01, 0.0, 0.0]\nrotation = [-1.5707963, 0.0, 0.0]\ntranslation = [0.0, 1.0, 5.0]\n\n[cam_02]\nname = \"side\"\nsize = [1280.0, 720.0]\nmatrix = [[900.0, 0.0, 640.0], [0.0, 900.0, 360.0], [0.0, 0.0, 1.0]]\ndistortions = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\nrotation = [-1.2, 1.2, 1.2]\ntranslation = [0.0, 1.0, 5.0]\n";
    formats::calibration::read_pose2sim_toml(toml.as_bytes()).unwrap_or_default()
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().ok_or("usage: ci_export OUT_DIR [FRAMES]")?);
    let frames: usize = args.next().map_or(Ok(600), |s| s.parse())?;
    std::fs::create_dir_all(&dir)?;
    let take = formats::synth::humanoid_take(frames, 120.0);
    formats::bvh::write(BufWriter::new(File::create(dir.join("take.bvh"))?), &take)?;
    formats::json::write(BufWriter::new(File::create(dir.join("take.json"))?), &take)?;
    let stats = formats::mcap_export::write(
        BufWriter::new(File::create(dir.join("take.mcap"))?),
        &take,
        &formats::mcap_export::McapOptions {
            cameras: cameras(),
            ..Default::default()
        },
    )?;
    println!(
        "wrote {} frames, {} joints, {} MCAP messages to {}",
        frames,
        take.skeleton.len(),
        stats.messages,
        dir.display()
    );
    Ok(())
}

//! Writes the exports that `scripts/ci-formats.sh` checks with independent readers: a synthetic
//! 31-joint humanoid take as BVH, motion JSON (with world positions) and MCAP (with two calibrated
//! cameras and their images).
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

/// A 2×2 red RGB PNG, written by hand (signature, IHDR, zlib IDAT, IEND; CRCs checked).
const PNG_2X2: [u8; 73] = [
    0x89, 0x50, 0x4e, 0x47, 0x0d, 0x0a, 0x1a, 0x0a, 0x00, 0x00, 0x00, 0x0d, 0x49, 0x48, 0x44, 0x52,
    0x00, 0x00, 0x00, 0x02, 0x00, 0x00, 0x00, 0x02, 0x08, 0x02, 0x00, 0x00, 0x00, 0xfd, 0xd4, 0x9a,
    0x73, 0x00, 0x00, 0x00, 0x10, 0x49, 0x44, 0x41, 0x54, 0x78, 0x9c, 0x63, 0x38, 0x61, 0x63, 0x03,
    0x44, 0x0c, 0x10, 0x0a, 0x00, 0x25, 0x3e, 0x05, 0x01, 0x74, 0x99, 0x94, 0x60, 0x00, 0x00, 0x00,
    0x00, 0x49, 0x45, 0x4e, 0x44, 0xae, 0x42, 0x60, 0x82,
];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().ok_or("usage: ci_export OUT_DIR [FRAMES]")?);
    let frames: usize = args.next().map_or(Ok(600), |s| s.parse())?;
    std::fs::create_dir_all(&dir)?;
    let take = formats::synth::humanoid_take(frames, 120.0);
    formats::bvh::write(BufWriter::new(File::create(dir.join("take.bvh"))?), &take)?;
    formats::json::write(BufWriter::new(File::create(dir.join("take.json"))?), &take)?;
    // Each camera films at 30 fps: a real (2×2) PNG per image, every fourth motion frame.
    let cams = cameras();
    let images = (0..frames).step_by(4).flat_map(|f| {
        let t_ns = formats::mcap_export::frame_time_nanos(0, f, 120.0);
        cams.iter()
            .map(move |c| {
                Ok(formats::mcap_export::ImageFrame {
                    camera: c.name.clone(),
                    t_ns,
                    format: "png".into(),
                    data: PNG_2X2.to_vec(),
                })
            })
            .collect::<Vec<_>>()
    });
    let stats = formats::mcap_export::write_with_images(
        BufWriter::new(File::create(dir.join("take.mcap"))?),
        &take,
        &formats::mcap_export::McapOptions {
            cameras: cams.clone(),
            ..Default::default()
        },
        images,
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

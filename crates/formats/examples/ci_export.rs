//! Writes the exports that `scripts/ci-formats.sh` checks with independent readers: a synthetic
//! 31-joint humanoid take as BVH, motion JSON (with world positions) and MCAP.
//!
//! Usage: `cargo run -p formats --example ci_export -- OUT_DIR [FRAMES]`

use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;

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
        &formats::mcap_export::McapOptions::default(),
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

//! Encode and decode speed at 640x480: `cargo run --release -p media --example bench [frames]`.
//!
//! Frames are generated before the clock starts, so only the crate's work (RGB->YUV, H.264,
//! muxing; demuxing, H.264, YUV->RGB) is timed.

use std::io::Cursor;
use std::time::Instant;

use media::{Fps, Mp4H264Reader, Mp4H264Writer};

const WIDTH: usize = 640;
const HEIGHT: usize = 480;

/// A gradient with a moving square, as in the tests, plus per-frame texture so every frame
/// has fresh detail to code.
fn pattern(t: usize) -> Vec<u8> {
    let side = HEIGHT / 4;
    let (sx, sy) = ((t * 5) % (WIDTH - side), (t * 3) % (HEIGHT - side));
    let mut rgb = Vec::with_capacity(WIDTH * HEIGHT * 3);
    for y in 0..HEIGHT {
        for x in 0..WIDTH {
            if (sx..sx + side).contains(&x) && (sy..sy + side).contains(&y) {
                rgb.extend_from_slice(&[240, 240, 240]);
            } else {
                let noise = ((x * 7 + y * 13 + t * 31) % 17) as u8;
                rgb.extend_from_slice(&[
                    (x * 255 / WIDTH) as u8 ^ noise,
                    (y * 255 / HEIGHT) as u8,
                    (((x + y + 2 * t) * 255) / (WIDTH + HEIGHT)) as u8,
                ]);
            }
        }
    }
    rgb
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = match std::env::args().nth(1) {
        Some(arg) => arg.parse()?,
        None => 300,
    };
    let inputs: Vec<Vec<u8>> = (0..frames).map(pattern).collect();

    let start = Instant::now();
    let mut writer = Mp4H264Writer::new(
        Cursor::new(Vec::new()),
        WIDTH as u32,
        HEIGHT as u32,
        Fps::integer(30)?,
    )?;
    for rgb in &inputs {
        writer.push_rgb(rgb)?;
    }
    let bytes = writer.finish()?.into_inner();
    let encode_secs = start.elapsed().as_secs_f64();

    let start = Instant::now();
    let mut reader = Mp4H264Reader::new(Cursor::new(bytes.as_slice()))?;
    let mut decoded = 0;
    while reader.next_frame()?.is_some() {
        decoded += 1;
    }
    let decode_secs = start.elapsed().as_secs_f64();
    assert_eq!(decoded, frames);

    // FNV-1a of the file, to compare outputs across builds (e.g. with and without OpenH264's
    // assembly) and machines.
    let fnv = bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    println!(
        "{frames} frames {WIDTH}x{HEIGHT}: encode {:.1} frames/s, decode {:.1} frames/s, \
         {} bytes ({:.2} Mbit/s at 30 fps), fnv1a {fnv:016x}",
        frames as f64 / encode_secs,
        frames as f64 / decode_secs,
        bytes.len(),
        bytes.len() as f64 * 8.0 * 30.0 / frames as f64 / 1e6
    );
    Ok(())
}

//! `orchesis motion import|export|info` and `orchesis laban notate|render`: the format readers and
//! writers, and Labanotation, without a server.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use anyhow::Context;
use formats::{Imported, MocapFormat};
use motion::{Motion, MotionData};

use crate::config::{LabanCommand, MotionCommand, ScoreFormat};
use crate::export::ExportFormat;

/// Reads a mocap file, choosing the reader from `format`, the file name or the first bytes.
pub fn read_file(
    path: &Path,
    format: Option<MocapFormat>,
) -> anyhow::Result<(MocapFormat, Imported)> {
    let mut file = File::open(path).with_context(|| format!("opening {}", path.display()))?;
    let mut head = Vec::with_capacity(4096);
    (&mut file).take(4096).read_to_end(&mut head)?;
    file.seek(SeekFrom::Start(0))?;
    let name = path.file_name().and_then(|n| n.to_str());
    let format = MocapFormat::resolve(format, name, &head)
        .with_context(|| format!("reading {}", path.display()))?;
    let imported = format
        .read(BufReader::with_capacity(1 << 20, file))
        .with_context(|| format!("reading {} as {format}", path.display()))?;
    Ok((format, imported))
}

/// Writes `out` through a temporary file beside it, renamed into place only once `write`
/// succeeded, so that a failed write never leaves a half-written file under the requested name.
fn write_beside(
    out: &Path,
    write: impl FnOnce(&std::fs::File) -> anyhow::Result<()>,
) -> anyhow::Result<()> {
    let dir = match out.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let tmp = tempfile::NamedTempFile::new_in(dir)
        .with_context(|| format!("creating a temporary file in {}", dir.display()))?;
    write(tmp.as_file())?;
    tmp.persist(out)
        .with_context(|| format!("writing {}", out.display()))?;
    Ok(())
}

/// Writes `m` to `out` in `format` (see [`write_beside`]).
pub fn write_file(out: &Path, format: ExportFormat, m: &Motion) -> anyhow::Result<()> {
    let name = out
        .file_stem()
        .and_then(|n| n.to_str())
        .unwrap_or("motion")
        .to_owned();
    write_beside(out, |file| {
        format
            .write(file, m, &name)
            .with_context(|| format!("writing {format}"))
    })
}

/// A one-object summary of a motion, as `motion info --json` prints it.
pub fn summary(format: MocapFormat, imported: &Imported) -> serde_json::Value {
    let m = &imported.motion;
    let joints: Vec<&str> = m
        .skeleton
        .joints()
        .iter()
        .map(|j| j.name.as_str())
        .collect();
    serde_json::json!({
        "format": format.name(),
        "data": match m.data { MotionData::Channels { .. } => "channels", MotionData::Positions { .. } => "positions" },
        "joints": joints.len(),
        "joint_names": joints,
        "frames": m.frame_count(),
        "fps": m.fps,
        "duration_s": m.duration_secs(),
        "source_unit": m.source.unit_name(),
        "source_axes": format!("{:?}", m.source.axes),
        "warnings": imported.warnings,
    })
}

pub fn run(command: MotionCommand) -> anyhow::Result<()> {
    match command {
        MotionCommand::Import { file, format, out } => {
            let (format, imported) = read_file(&file, format)?;
            for w in &imported.warnings {
                eprintln!("warning: {w}");
            }
            write_file(&out, ExportFormat::Json, &imported.motion)?;
            let m = &imported.motion;
            println!(
                "imported {} ({format}): {} joints, {} frames at {} fps -> {}",
                file.display(),
                m.skeleton.joints().len(),
                m.frame_count(),
                m.fps,
                out.display()
            );
        }
        MotionCommand::Export { file, format, out } => {
            let (_, imported) = read_file(&file, None)?;
            for w in &imported.warnings {
                eprintln!("warning: {w}");
            }
            write_file(&out, format, &imported.motion)?;
            println!(
                "exported {} as {format} -> {}",
                file.display(),
                out.display()
            );
        }
        MotionCommand::Info { file, format, json } => {
            let (format, imported) = read_file(&file, format)?;
            let s = summary(format, &imported);
            if json {
                println!("{s}");
            } else {
                println!("file:      {}", file.display());
                println!("format:    {}", s["format"].as_str().unwrap_or(""));
                println!("data:      {}", s["data"].as_str().unwrap_or(""));
                println!("joints:    {}", s["joints"]);
                println!("frames:    {}", s["frames"]);
                println!("rate:      {} fps", s["fps"]);
                println!("duration:  {:.3} s", imported.motion.duration_secs());
                println!(
                    "units:     {} ({})",
                    s["source_unit"].as_str().unwrap_or(""),
                    s["source_axes"].as_str().unwrap_or("")
                );
                if imported.warnings.is_empty() {
                    println!("warnings:  none");
                }
                for w in &imported.warnings {
                    println!("warning:   {w}");
                }
            }
        }
    }
    Ok(())
}

/// Writes `bytes` to `out` (see [`write_beside`]).
fn write_bytes(out: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    write_beside(out, |mut file| {
        Ok(std::io::Write::write_all(&mut file, bytes)?)
    })
}

/// A score in either format: Orchesis score JSON carries a top-level `version`, LabanotationSuite
/// JSON one object named after its recording.
fn read_score(text: &str) -> anyhow::Result<laban::Score> {
    let v: serde_json::Value = serde_json::from_str(text)?;
    if v.get("version").is_some() {
        Ok(laban::Score::from_json(text)?)
    } else {
        Ok(laban::read_ls(text)?.1)
    }
}

pub fn laban(command: LabanCommand) -> anyhow::Result<()> {
    match command {
        LabanCommand::Notate {
            file,
            out,
            tempo,
            format,
        } => {
            if let Some(t) = tempo
                && !(t.is_finite() && (20.0..=400.0).contains(&t))
            {
                anyhow::bail!("--tempo must be between 20 and 400 beats per minute, got {t}");
            }
            let (_, imported) = read_file(&file, None)?;
            let options = laban::NotateOptions {
                tempo_bpm: tempo,
                ..Default::default()
            };
            let score = laban::notate(&imported.motion, &options)
                .with_context(|| format!("notating {}", file.display()))?;
            let text = match format {
                ScoreFormat::Orchesis => score.to_json(),
                ScoreFormat::Labanotationsuite => {
                    let name = file
                        .file_stem()
                        .and_then(|s| s.to_str())
                        .unwrap_or("motion");
                    laban::write_ls(&score, name, laban::LsFlavour::Frames).with_context(|| {
                        format!("writing {} as LabanotationSuite JSON", file.display())
                    })?
                }
            };
            write_bytes(&out, text.as_bytes())?;
            println!(
                "notated {}: {} symbols, {} frames -> {}",
                file.display(),
                score.symbols.len(),
                score.frames.len(),
                out.display()
            );
        }
        LabanCommand::Render { file, out } => {
            let text = std::fs::read_to_string(&file)
                .with_context(|| format!("reading {}", file.display()))?;
            let score = read_score(&text)
                .with_context(|| format!("reading {} as a score", file.display()))?;
            write_bytes(&out, laban::render_svg(&score).as_bytes())?;
            println!("rendered {} -> {}", file.display(), out.display());
        }
        LabanCommand::Search {
            query,
            server,
            token,
            json,
        } => search(&query, &server, token.as_deref(), json)?,
    }
    Ok(())
}

/// `orchesis laban search`: asks the server, prints the hits (or its JSON), and on a query the
/// server refuses, the reason with a caret under the position.
fn search(query: &str, server: &str, token: Option<&str>, json: bool) -> anyhow::Result<()> {
    let url = format!("{}/api/v1/search", server.trim_end_matches('/'));
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let (status, body): (reqwest::StatusCode, serde_json::Value) = runtime.block_on(async {
        let mut req = reqwest::Client::new().get(&url).query(&[("q", query)]);
        if let Some(t) = token {
            req = req.bearer_auth(t);
        }
        let r = req.send().await.with_context(|| format!("asking {url}"))?;
        let status = r.status();
        let body = r
            .json()
            .await
            .with_context(|| format!("reading the answer of {url}"))?;
        anyhow::Ok((status, body))
    })?;
    if !status.is_success() {
        let detail = body["detail"].as_str().unwrap_or("no detail");
        let mut msg = format!("the server refused the search ({status}): {detail}");
        if let Some(pos) = body["position"].as_u64() {
            // The caret goes under the character at the byte offset.
            let col = query
                .char_indices()
                .take_while(|(i, _)| (*i as u64) < pos)
                .count();
            msg.push_str(&format!("\n  {query}\n  {}^", " ".repeat(col)));
        }
        anyhow::bail!(msg);
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&body)?);
        return Ok(());
    }
    let hits = body["hits"].as_array().cloned().unwrap_or_default();
    println!(
        "{} hit{} for `{}` over {} scores ({:.1} ms)",
        hits.len(),
        if hits.len() == 1 { "" } else { "s" },
        body["query"].as_str().unwrap_or(query),
        body["scores"],
        body["took_ms"].as_f64().unwrap_or(0.0)
    );
    for (i, h) in hits.iter().enumerate() {
        let s = |k: &str| h[k].as_f64().unwrap_or(f64::NAN) / 1000.0;
        println!(
            "{:>3}. {:.3}  {}  {:.2}–{:.2} s  motion {} ({}) take {}{}",
            i + 1,
            h["similarity"].as_f64().unwrap_or(0.0),
            if h["mirrored"] == true {
                "mirrored"
            } else {
                "        "
            },
            s("t_start_ms"),
            s("t_end_ms"),
            h["motion_id"].as_str().unwrap_or("?"),
            h["motion_name"].as_str().unwrap_or("?"),
            h["take_id"].as_str().unwrap_or("?"),
            match h["tempo"].as_f64() {
                Some(t) if (t - 1.0).abs() > 0.01 => format!(", played ×{t:.2}"),
                _ => String::new(),
            }
        );
    }
    Ok(())
}

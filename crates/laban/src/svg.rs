//! SVG rendering of a score as a Labanotation staff read from bottom to top: the centre line, columns,
//! the double bar line with the starting position below it, bar lines and beat ticks, direction signs
//! with level shading (striped = high, dot = middle, black = low) and length = duration, holds, turn
//! signs and jumps. It writes a string; it opens no files.
//!
//! The sign shapes follow the standard ones in simplified outline: place is a rectangle; forward and
//! back are rectangles pointed at the top and the bottom; side signs are triangles pointing to their
//! side; the diagonals are rectangles with the corner towards their direction cut away.

use std::fmt::Write;

use crate::score::{Direction, Level, Part, Rotation, Score, SymbolKind};

/// Pixels per beat along the staff.
const BEAT_PX: f64 = 36.0;
/// Width of a column.
const COL_PX: f64 = 26.0;
/// Margin around the staff.
const MARGIN: f64 = 40.0;
/// Room at the bottom for the starting position and the column names.
const FOOT_PX: f64 = 90.0;

/// Renders a score as a standalone SVG document.
pub fn render_svg(score: &Score) -> String {
    let columns: Vec<Part> = if score.columns.is_empty() {
        vec![Part::LeftSupport, Part::RightSupport]
    } else {
        score.columns.clone()
    };
    let beats = score_beats(score);
    let width = 2.0 * MARGIN + columns.len() as f64 * COL_PX;
    let height = MARGIN + beats * BEAT_PX + FOOT_PX;
    // y of a beat: time runs upward from the double bar line.
    let y0 = MARGIN + beats * BEAT_PX;
    let y = |beat: f64| y0 - beat * BEAT_PX;
    let x = |i: usize| MARGIN + i as f64 * COL_PX;
    let col = |p: Part| columns.iter().position(|&q| q == p);
    // The centre line sits left of the first right-side column of the staff order.
    let centre_i = columns
        .iter()
        .position(|&p| rank(p) >= rank(Part::RightSupport))
        .unwrap_or(columns.len() / 2);
    // Outer staff lines enclose supports and leg gestures.
    let inner = |p: Part| {
        matches!(
            p,
            Part::LeftSupport | Part::RightSupport | Part::LeftLeg | Part::RightLeg
        )
    };
    let left_line = columns.iter().position(|&p| inner(p)).unwrap_or(centre_i);
    let right_line = columns
        .iter()
        .rposition(|&p| inner(p))
        .map_or(centre_i, |i| i + 1);

    let mut s = String::new();
    let _ = write!(
        s,
        r##"<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.0} {height:.0}" font-family="sans-serif" font-size="9">
<defs><pattern id="high" width="5" height="5" patternUnits="userSpaceOnUse" patternTransform="rotate(45)"><rect width="5" height="5" fill="white"/><line x1="0" y1="0" x2="0" y2="5" stroke="black" stroke-width="2"/></pattern></defs>
<rect width="100%" height="100%" fill="white"/>
"##
    );
    // Staff lines.
    for i in [left_line, centre_i, right_line] {
        let _ = writeln!(
            s,
            r#"<line x1="{0:.1}" y1="{1:.1}" x2="{0:.1}" y2="{2:.1}" stroke="black" stroke-width="{3}"/>"#,
            x(i),
            y(beats),
            y(0.0),
            if i == centre_i { 1.2 } else { 0.8 }
        );
    }
    // Double bar line, bar lines and beat ticks.
    let (xl, xr) = (x(left_line) - 4.0, x(right_line) + 4.0);
    for dy in [0.0, 3.0] {
        let _ = writeln!(
            s,
            r#"<line x1="{xl:.1}" y1="{0:.1}" x2="{xr:.1}" y2="{0:.1}" stroke="black" stroke-width="1.2"/>"#,
            y(0.0) + dy
        );
    }
    let per_bar = score.meter.beats_per_bar.max(1) as usize;
    for b in 1..=(beats as usize) {
        let yb = y(b as f64);
        if b % per_bar == 0 {
            let _ = writeln!(
                s,
                r#"<line x1="{xl:.1}" y1="{yb:.1}" x2="{xr:.1}" y2="{yb:.1}" stroke="black" stroke-width="0.8"/><text x="{:.1}" y="{:.1}">{}</text>"#,
                xl - 14.0,
                yb + 3.0,
                b / per_bar
            );
        } else {
            let xc = x(centre_i);
            let _ = writeln!(
                s,
                r#"<line x1="{:.1}" y1="{yb:.1}" x2="{:.1}" y2="{yb:.1}" stroke="black" stroke-width="0.8"/>"#,
                xc - 3.0,
                xc + 3.0
            );
        }
    }
    // The starting position, below the double bar line.
    for (part, pose) in &score.start_position {
        if let Some(i) = col(*part) {
            sign(
                &mut s,
                x(i),
                y(0.0) + 10.0 + 22.0,
                22.0,
                pose.dir,
                pose.level,
            );
        }
    }
    // Direction signs and holds.
    for sym in &score.symbols {
        let Some(i) = col(sym.part) else { continue };
        let top = y(sym.start_beat + sym.dur_beats);
        let h = sym.dur_beats * BEAT_PX;
        match sym.kind {
            SymbolKind::Direction => sign(&mut s, x(i), top + h, h, sym.dir, sym.level),
            SymbolKind::Hold => {
                // The hold (retention) sign: a small circle at the start of the held span.
                let _ = writeln!(
                    s,
                    r#"<circle cx="{:.1}" cy="{:.1}" r="4" fill="white" stroke="black" stroke-width="1.2"/>"#,
                    x(i) + COL_PX / 2.0,
                    top + h - 6.0
                );
            }
        }
    }
    // Turn signs across the support columns: a parallelogram slanted the way of the turn, with the
    // amount written inside.
    let (tl, tr) = (x(centre_i) - COL_PX + 3.0, x(centre_i) + COL_PX - 3.0);
    for t in &score.turns {
        let (bottom, top) = (y(t.start_beat), y(t.start_beat + t.dur_beats));
        let slant = 6.0;
        let (a, b) = match t.rotation {
            // A right (clockwise) turn slants up to the right, a left turn up to the left.
            Rotation::Right => (slant, 0.0),
            Rotation::Left => (0.0, slant),
        };
        let _ = writeln!(
            s,
            r#"<polygon points="{:.1},{:.1} {:.1},{:.1} {:.1},{:.1} {:.1},{:.1}" fill="white" stroke="black" stroke-width="1.2"/><text x="{:.1}" y="{:.1}" text-anchor="middle">{}/8</text>"#,
            tl,
            bottom - b,
            tr,
            bottom - a,
            tr,
            top - b,
            tl,
            top - a,
            (tl + tr) / 2.0,
            (top + bottom) / 2.0 + 3.0,
            t.eighths
        );
    }
    // Jumps: the gap in the support columns, bracketed so that it reads as intended.
    for j in &score.jumps {
        let (bottom, top) = (y(j.start_beat), y(j.start_beat + j.dur_beats));
        let _ = writeln!(
            s,
            r#"<path d="M{:.1},{bottom:.1} v-3 M{:.1},{bottom:.1} v-3 M{:.1},{top:.1} v3 M{:.1},{top:.1} v3" stroke="black" stroke-width="1"/>"#,
            tl, tr, tl, tr
        );
    }
    // Column names.
    for (i, p) in columns.iter().enumerate() {
        let (cx, cy) = (x(i) + COL_PX / 2.0, y(0.0) + 50.0);
        let _ = writeln!(
            s,
            r#"<text x="{cx:.1}" y="{cy:.1}" transform="rotate(60 {cx:.1} {cy:.1})">{}</text>"#,
            p.name()
        );
    }
    s.push_str("</svg>\n");
    s
}

fn rank(p: Part) -> usize {
    Part::STAFF
        .iter()
        .position(|&q| q == p)
        .unwrap_or(Part::STAFF.len())
}

/// The length of the staff in beats: the last symbol's end, or the duration, at least one bar.
fn score_beats(score: &Score) -> f64 {
    let by_symbols = score
        .symbols
        .iter()
        .map(|s| s.start_beat + s.dur_beats)
        .chain(score.turns.iter().map(|t| t.start_beat + t.dur_beats))
        .chain(score.jumps.iter().map(|j| j.start_beat + j.dur_beats))
        .fold(0.0, f64::max);
    let by_time = score.duration_ms / score.tempo.beat_ms();
    let bar = f64::from(score.meter.beats_per_bar.max(1));
    // Capped so that a corrupt score cannot ask for a kilometre-long drawing.
    by_symbols.max(by_time).max(bar).ceil().min(100_000.0)
}

/// A direction sign in the column at `x`, bottom edge at `bottom`, `h` tall, shaded by level.
fn sign(s: &mut String, x: f64, bottom: f64, h: f64, dir: Direction, level: Level) {
    let (l, r) = (x + 3.0, x + COL_PX - 3.0);
    let (b, t) = (bottom - 1.0, bottom - h + 1.0);
    let cut = ((r - l) * 0.6).min((b - t) * 0.5);
    let mid = (l + r) / 2.0;
    let points: Vec<(f64, f64)> = match dir {
        Direction::Place => vec![(l, b), (r, b), (r, t), (l, t)],
        Direction::Forward => vec![(l, b), (r, b), (r, t + cut), (mid, t), (l, t + cut)],
        Direction::Back => vec![(l, b - cut), (mid, b), (r, b - cut), (r, t), (l, t)],
        Direction::Right => vec![(l, b), (r, (b + t) / 2.0), (l, t)],
        Direction::Left => vec![(r, b), (l, (b + t) / 2.0), (r, t)],
        Direction::RightForward => vec![(l, b), (r, b), (r, t + cut), (r - cut, t), (l, t)],
        Direction::LeftForward => vec![(l, b), (r, b), (r, t), (l + cut, t), (l, t + cut)],
        Direction::RightBack => vec![(l, b), (r - cut, b), (r, b - cut), (r, t), (l, t)],
        Direction::LeftBack => vec![(l, b - cut), (l + cut, b), (r, b), (r, t), (l, t)],
    };
    let fill = match level {
        Level::High => "url(#high)",
        Level::Middle => "white",
        Level::Low => "black",
    };
    let pts: Vec<String> = points
        .iter()
        .map(|(px, py)| format!("{px:.1},{py:.1}"))
        .collect();
    let _ = write!(
        s,
        r#"<polygon points="{}" fill="{fill}" stroke="black" stroke-width="1.2"/>"#,
        pts.join(" ")
    );
    if level == Level::Middle {
        let cx = points.iter().map(|p| p.0).sum::<f64>() / points.len() as f64;
        let _ = write!(
            s,
            r#"<circle cx="{cx:.1}" cy="{:.1}" r="2" fill="black"/>"#,
            (b + t) / 2.0
        );
    }
    s.push('\n');
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use super::*;
    use crate::score::{Meter, Pose, SCORE_VERSION, Symbol, Tempo, TempoSource, Turn};

    fn score() -> Score {
        let sym = |part, kind, dir, level, start_beat: f64, dur_beats: f64| Symbol {
            part,
            kind,
            dir,
            level,
            start_beat,
            dur_beats,
            t_start_ms: start_beat * 500.0,
            t_end_ms: (start_beat + dur_beats) * 500.0,
            confidence: 1.0,
        };
        Score {
            version: SCORE_VERSION,
            fps: 30.0,
            duration_ms: 4000.0,
            tempo: Tempo {
                bpm: 120.0,
                source: TempoSource::Given,
            },
            meter: Meter {
                beats_per_bar: 4,
                beat_unit: 4,
            },
            columns: vec![
                Part::LeftUpperArm,
                Part::LeftSupport,
                Part::RightSupport,
                Part::RightUpperArm,
            ],
            start_position: BTreeMap::from([(
                Part::RightUpperArm,
                Pose {
                    dir: Direction::Place,
                    level: Level::Low,
                },
            )]),
            keyframes: vec![],
            symbols: vec![
                sym(
                    Part::RightUpperArm,
                    SymbolKind::Direction,
                    Direction::Forward,
                    Level::High,
                    0.0,
                    2.0,
                ),
                sym(
                    Part::RightUpperArm,
                    SymbolKind::Hold,
                    Direction::Forward,
                    Level::High,
                    2.0,
                    1.0,
                ),
                sym(
                    Part::LeftUpperArm,
                    SymbolKind::Direction,
                    Direction::Left,
                    Level::Middle,
                    1.0,
                    1.0,
                ),
                sym(
                    Part::RightSupport,
                    SymbolKind::Direction,
                    Direction::Place,
                    Level::Low,
                    0.0,
                    1.0,
                ),
            ],
            turns: vec![Turn {
                rotation: Rotation::Right,
                eighths: 2,
                start_beat: 4.0,
                dur_beats: 1.0,
                t_start_ms: 2000.0,
                t_end_ms: 2500.0,
                confidence: 1.0,
            }],
            jumps: vec![],
            frames: vec![],
        }
    }

    #[test]
    fn draws_every_symbol_with_its_shading() {
        let svg = render_svg(&score());
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        // Four signs (three symbols and the starting position) and the turn are polygons.
        assert_eq!(svg.matches("<polygon").count(), 5, "{svg}");
        assert_eq!(svg.matches("fill=\"url(#high)\"").count(), 1);
        assert_eq!(svg.matches("fill=\"black\" stroke").count(), 2); // low: support and start
        assert!(svg.contains("<circle") && svg.contains("2/8"));
        // 8 beats (duration 4 s at 120 bpm): two bar lines, six beat ticks.
        assert!(svg.contains(">1</text>") && svg.contains(">2</text>"));
    }

    #[test]
    fn an_empty_score_is_a_staff() {
        let mut s = score();
        s.symbols.clear();
        s.turns.clear();
        s.start_position.clear();
        s.duration_ms = 0.0;
        let svg = render_svg(&s);
        assert_eq!(svg.matches("<polygon").count(), 0);
        assert!(svg.contains("<line"));
    }
}

#!/usr/bin/env python3
"""Films the evaluation batch for `orchesis eval --batch`: N synthetic takes (30 frames by default) with varied
motions, body proportions, camera layouts and noise, every take a pure function of its index.

The motions are the held-out phrases only (turn, jump, travelling-steps, deep-bend, bow, alone or
two in a row, facing any way, mirrored or not, at varied amplitude and tempo): the estimator was
tuned on arm-circles, port-de-bras and kick, which never appear here.

    scripts/make-eval-batch.py OUT_DIR [N] [--orchesis PATH]
"""

import argparse
import random
import subprocess
import sys
from pathlib import Path

HELD_OUT = ["turn", "jump", "travelling-steps", "deep-bend", "bow"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("n", type=int, nargs="?", default=100)
    ap.add_argument("--orchesis", default="target/release/orchesis")
    ap.add_argument("--frames", type=int, default=30)
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for i in range(args.n):
        take = args.out / f"take_{i:03d}"
        if (take / "take.json").is_file():
            continue
        rng = random.Random(1000 + i)
        phrases = [rng.choice(HELD_OUT)]
        if rng.random() < 0.4:
            phrases.append(rng.choice(HELD_OUT))
        cmd = [
            args.orchesis, "synth", "--out", str(take),
            "--phrase", ",".join(phrases),
            "--frames", str(args.frames),
            "--fps", "30",
            "--cameras", str(rng.choice([4, 4, 4, 5, 6, 8])),
            "--size", "640x480",
            "--rig-radius", f"{rng.uniform(3.0, 4.5):.2f}",
            "--rig-height", f"{rng.uniform(1.2, 2.0):.2f}",
            "--fov", f"{rng.uniform(52.0, 68.0):.1f}",
            "--body-height", f"{rng.uniform(1.52, 1.92):.3f}",
            "--girth", f"{rng.uniform(0.85, 1.2):.2f}",
            "--noise", f"{rng.uniform(1.0, 4.0):.1f}",
            "--facing", f"{rng.uniform(-180.0, 180.0):.1f}",
            "--amplitude", f"{rng.uniform(0.8, 1.2):.2f}",
            "--tempo", f"{rng.uniform(0.8, 1.3):.2f}",
            "--seed", str(i + 1),
        ]
        if rng.random() < 0.5:
            cmd.append("--mirror")
        print(f"[{i + 1}/{args.n}] {take.name}: {','.join(phrases)}", file=sys.stderr, flush=True)
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return 0


if __name__ == "__main__":
    sys.exit(main())

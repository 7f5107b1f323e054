#!/usr/bin/env python3
"""Time to an accuracy: the error of each solver's std series against a converged reference, per second of
compute, on the paper's 2 % and 10 % cases.

Runs `gearuq run` (a release build: `cargo build --release` first) on one spec per case holding every solver
(mc random / lhs / sobol at a few sample counts and seeds, pc, collocation, adaptive), and one spec with the
reference (adaptive collocation at tolerance 1e-7, checked against collocation with many nodes). Prints a Markdown table and
writes an SVG plot of error against seconds (no network, no plotting library: the SVG is written by hand).

    python3 scripts/accuracy-per-second.py --bin target/release/gearuq --svg docs/accuracy-per-second.svg

The error of a solver is the relative L2 distance of its std series from the reference's, the largest over
the eight coordinate series (`uq::relative_l2` on the std alone). The time is the solver's `elapsed_s` in the
result (wall time of its solve, threads included); timings on a loaded machine are noisy.
"""

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile

CASES = {"2 %": 0.02, "10 %": 0.1}
SAMPLES = [1024, 4096, 16384]
SEEDS = [1]


def spec(std, solvers):
    return {
        "name": f"accuracy per second, wheel radius std {std}",
        "preset": "guerine2015",
        "uncertain": [{"parameter": "wheel_radius", "distribution": {"kind": "normal", "mean": 1.0, "std": std}}],
        "solvers": solvers,
    }


def run(binary, body, threads):
    with tempfile.TemporaryDirectory() as tmp:
        path, out = os.path.join(tmp, "spec.json"), os.path.join(tmp, "result.json")
        with open(path, "w") as f:
            json.dump(body, f)
        cmd = [binary, "run", path, "--out", out, "--quiet"]
        if threads:
            cmd += ["--threads", str(threads)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        with open(out) as f:
            return json.load(f)


def std_error(solver, reference):
    worst = 0.0
    for name, ref in reference.items():
        got = solver["series"][name]["std"]
        num = sum((a - b) ** 2 for a, b in zip(got, ref))
        den = sum(b * b for b in ref)
        worst = max(worst, math.sqrt(num / den))
    return worst


def solvers(samples, seeds, examples_run):
    out = []
    for sampling in ["random", "lhs", "sobol"]:
        for n in samples:
            for seed in seeds:
                entry = {"method": "mc", "samples": n, "seed": seed, "label": f"mc-{sampling}-{n}-s{seed}"}
                if sampling != "random":
                    entry["sampling"] = sampling
                out.append(entry)
    # The examples' run: 100,000 random samples, whose tail-mass warning (or its absence) is printed.
    if examples_run:
        out.append({"method": "mc", "samples": 100000, "seed": 2015, "label": "mc-random-100000"})
    out += [{"method": "pc", "order": k} for k in [2, 4, 8]]
    out += [{"method": "collocation", "nodes": k} for k in [8, 16, 32, 64]]
    out += [{"method": "adaptive", "tolerance": t} for t in [1e-3, 1e-4, 1e-5]]
    return out


def family(label):
    for f in ["mc-random", "mc-lhs", "mc-sobol", "pc", "collocation", "adaptive"]:
        if label.startswith(f):
            return f
    return label


def rows_of(result, reference):
    """One row per solver, mc seeds averaged: (family, label, runs, seconds, error)."""
    grouped = {}
    for s in result["solvers"]:
        label = s["label"].rsplit("-s", 1)[0] if s["label"].startswith("mc-") else s["label"]
        grouped.setdefault(label, []).append(s)
    rows = []
    for label, entries in grouped.items():
        errors = [std_error(s, reference) for s in entries]
        rms = math.sqrt(sum(e * e for e in errors) / len(errors))
        seconds = sum(s["elapsed_s"] for s in entries) / len(entries)
        rows.append((family(label), label, entries[0]["runs"], seconds, rms, len(entries)))
    return rows


COLOURS = {
    "mc-random": "#1f77b4",
    "mc-lhs": "#ff7f0e",
    "mc-sobol": "#2ca02c",
    "pc": "#9467bd",
    "collocation": "#8c564b",
    "adaptive": "#d62728",
}


def svg(panels, path):
    """Log-log error against seconds, one panel per case."""
    width, height, margin = 460, 360, 60
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width * len(panels)}" height="{height + 40}" '
             'font-family="sans-serif" font-size="11">', '<rect width="100%" height="100%" fill="white"/>']
    all_rows = [r for _, rows in panels for r in rows if r[4] > 0 and r[3] > 0]
    xmin = math.floor(math.log10(min(r[3] for r in all_rows)))
    xmax = math.ceil(math.log10(max(r[3] for r in all_rows)))
    ymin = math.floor(math.log10(min(r[4] for r in all_rows)))
    ymax = math.ceil(math.log10(max(r[4] for r in all_rows)))
    for k, (title, rows) in enumerate(panels):
        ox = k * width

        def px(x):
            return ox + margin + (math.log10(x) - xmin) / (xmax - xmin) * (width - margin - 20)

        def py(y):
            return 20 + (ymax - math.log10(y)) / (ymax - ymin) * (height - margin - 20)

        parts.append(f'<text x="{ox + width / 2}" y="14" text-anchor="middle" font-weight="bold">'
                     f'wheel radius std {title}</text>')
        for e in range(xmin, xmax + 1):
            x = px(10.0 ** e)
            parts.append(f'<line x1="{x:.1f}" y1="20" x2="{x:.1f}" y2="{height - margin:.1f}" stroke="#ddd"/>')
            parts.append(f'<text x="{x:.1f}" y="{height - margin + 14:.1f}" text-anchor="middle">1e{e}</text>')
        for e in range(ymin, ymax + 1):
            y = py(10.0 ** e)
            parts.append(f'<line x1="{ox + margin}" y1="{y:.1f}" x2="{ox + width - 20}" y2="{y:.1f}" stroke="#ddd"/>')
            parts.append(f'<text x="{ox + margin - 4}" y="{y + 4:.1f}" text-anchor="end">1e{e}</text>')
        parts.append(f'<text x="{ox + width / 2}" y="{height - margin + 30}" text-anchor="middle">seconds</text>')
        parts.append(f'<text x="{ox + 14}" y="{height / 2}" transform="rotate(-90 {ox + 14} {height / 2})" '
                     'text-anchor="middle">relative L2 error of the std</text>')
        for fam, colour in COLOURS.items():
            pts = sorted((r[3], r[4]) for r in rows if r[0] == fam and r[3] > 0 and r[4] > 0)
            if not pts:
                continue
            line = " ".join(f"{px(x):.1f},{py(y):.1f}" for x, y in pts)
            parts.append(f'<polyline points="{line}" fill="none" stroke="{colour}" stroke-width="1.5"/>')
            for x, y in pts:
                parts.append(f'<circle cx="{px(x):.1f}" cy="{py(y):.1f}" r="2.5" fill="{colour}"/>')
    for i, (fam, colour) in enumerate(COLOURS.items()):
        x = 20 + i * 120
        parts.append(f'<rect x="{x}" y="{height + 16}" width="12" height="12" fill="{colour}"/>')
        parts.append(f'<text x="{x + 16}" y="{height + 26}">{fam}</text>')
    parts.append("</svg>")
    with open(path, "w") as f:
        f.write("\n".join(parts) + "\n")


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--bin", default="target/release/gearuq")
    p.add_argument("--svg", default="docs/accuracy-per-second.svg")
    p.add_argument("--threads", type=int, default=0)
    p.add_argument("--reference-nodes", type=int, default=384)
    p.add_argument("--quick", action="store_true", help="two small sample counts, one seed: checks the script")
    args = p.parse_args()
    samples, seeds = ([160, 640], [1]) if args.quick else (SAMPLES, SEEDS)

    panels = []
    print("| case | solver | runs | seconds | std error |")
    print("|---|---|---|---|---|")
    for title, std in CASES.items():
        # Collocation does not converge at 10 % (the response is rough in the radius over 100 mesh periods):
        # the reference is adaptive collocation at 1e-7, checked against collocation with many nodes.
        nodes = args.reference_nodes
        ref = run(args.bin, spec(std, [{"method": "collocation", "nodes": nodes},
                                       {"method": "adaptive", "tolerance": 1e-7, "max_runs": 200000}]), args.threads)
        reference = {k: v["std"] for k, v in ref["solvers"][1]["series"].items()}
        agreement = std_error(ref["solvers"][0], reference)
        print(f"{title}: reference adaptive-1e-7 (own estimate {ref['solvers'][1]['error_estimate']:.1e}, "
              f"{ref['solvers'][1]['runs']} runs); collocation-{nodes} is {agreement:.1e} from it", file=sys.stderr)
        # A job holds at most 16 solvers (max_solvers): run them in jobs of 16.
        entries = solvers(samples, seeds, not args.quick)
        result = {"solvers": []}
        for k in range(0, len(entries), 16):
            result["solvers"] += run(args.bin, spec(std, entries[k:k + 16]), args.threads)["solvers"]
        rows = rows_of(result, reference)
        for entry in result["solvers"]:
            for w in entry.get("warnings", []):
                if w.startswith("tail mass"):
                    print(f"{title} {entry['label']}: {w}", file=sys.stderr)
        for fam, label, runs, seconds, error, count in rows:
            seeded = f" (rms of {count} seeds)" if count > 1 else ""
            print(f"| {title} | {label}{seeded} | {runs} | {seconds:.3g} | {error:.2e} |")
        panels.append((title, rows))
    svg(panels, args.svg)


if __name__ == "__main__":
    main()

"""How the surrogate methods' QoI distributions compare with a 10^6-sample Monte Carlo.

Usage (from the repository root, with a release build; the two Monte Carlo runs take about 15 minutes each on
2 cores):

    for s in 02 10; do
      target/release/gearuq run scripts/qoi-accuracy/mc-sigma$s.json --out mc-$s.json
      target/release/gearuq run scripts/qoi-accuracy/surrogates-sigma$s.json --out sur-$s.json
    done
    python3 scripts/qoi-accuracy/compare.py mc-02.json sur-02.json mc-10.json sur-10.json

Prints one Markdown row per case, solver and quantity: the statistics (mean, std, quantiles, exceedances)
that fall outside the Monte Carlo's 95 % interval widened by sqrt(2), since the surrogates' own 10^6 draws
carry the same sampling error, and by how much. Monte Carlo's intervals are those of its result (order
statistics for quantiles, Wilson for exceedances); the mean's is 1.96 std / sqrt(N), and the std's
1.96 std sqrt((kurtosis - 1) / 4N), with the kurtosis read off the result's histogram (the result carries
no fourth moment of a quantity), so it is approximate where the distribution has a long tail.
"""
import json
import math
import sys


def statistics(q):
    out = {"mean": q["mean"], "std": q["std"]}
    out.update({f"q{p}": v for p, v in q["quantiles"].items()})
    out.update({f"P>{e['threshold']:g}": e["probability"] for e in q.get("exceedance", [])})
    return out


def intervals(q, n):
    edges, density = q["histogram"]["edges"], q["histogram"]["density"]
    mass = [(edges[i + 1] - edges[i]) * density[i] for i in range(len(density))]
    centre = [(edges[i + 1] + edges[i]) / 2 for i in range(len(density))]
    total = sum(mass)
    m2 = sum(w * (x - q["mean"]) ** 2 for w, x in zip(mass, centre)) / total
    m4 = sum(w * (x - q["mean"]) ** 4 for w, x in zip(mass, centre)) / total
    kurtosis = m4 / (m2 * m2) if m2 > 0 else 3.0
    se_mean = q["std"] / math.sqrt(n)
    se_std = q["std"] * math.sqrt(max(kurtosis - 1, 0) / (4 * n))
    out = {
        "mean": (q["mean"] - 1.96 * se_mean, q["mean"] + 1.96 * se_mean),
        "std": (q["std"] - 1.96 * se_std, q["std"] + 1.96 * se_std),
    }
    out.update({f"q{p}": tuple(v) for p, v in q["quantiles_ci95"].items()})
    out.update({f"P>{e['threshold']:g}": tuple(e["ci95"]) for e in q.get("exceedance", [])})
    return out


def rows(case, mc_file, surrogate_file):
    mc = json.load(open(mc_file))["solvers"][0]
    for solver in json.load(open(surrogate_file))["solvers"]:
        for label, q in mc["quantities"].items():
            reference, interval = statistics(q), intervals(q, mc["samples"])
            got = statistics(solver["quantities"][label])
            off = []
            for name, value in reference.items():
                low, high = interval[name]
                half = (high - low) / 2 * math.sqrt(2)
                if abs(got[name] - value) > half + 1e-12 * abs(value):
                    if value != 0:
                        off.append(f"{name} {100 * (got[name] - value) / abs(value):+.2g} %")
                    else:
                        off.append(f"{name} {got[name]:.3g} (Monte Carlo: 0)")
            verdict = ", ".join(off) if off else "all within"
            print(f"| {case} | {solver['label']} | {label} | {verdict} |")


def main(args):
    if len(args) % 2 or not args:
        sys.exit(__doc__)
    print("| case | solver | quantity | outside the interval |")
    print("|---|---|---|---|")
    for mc_file, surrogate_file in zip(args[::2], args[1::2]):
        rows(mc_file, mc_file, surrogate_file)


if __name__ == "__main__":
    main(sys.argv[1:])

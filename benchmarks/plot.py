"""Log-log plots of solves/s against batch size from ``results/peers_{cpu,gpu}.json``:
one line per system; peers that solve one environment at a time (mink, the seed
loop) are drawn as horizontal lines at their per-environment rate.

    python -m benchmarks.plot        # writes results/peers_cpu.png, results/peers_gpu.png
"""

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"


def plot(path: Path):
    payload = json.loads(path.read_text())
    rows = payload["results"]
    systems = list(dict.fromkeys(r["system"] for r in rows))
    batches = sorted({r["batch"] for r in rows})
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for i, name in enumerate(systems):
        rs = sorted((r for r in rows if r["system"] == name), key=lambda r: r["batch"])
        color = f"C{i % 10}"
        if "problems" in rs[0]:  # a one-at-a-time loop
            ax.axhline(rs[0]["solves_per_s"], ls="--", lw=1.2, label=name, color=color)
        else:
            ax.plot(
                [r["batch"] for r in rs], [r["solves_per_s"] for r in rs], marker="o", ms=3, label=name, color=color
            )
    fl = payload.get("floor")
    if fl:
        ax.scatter(
            [fl["batch"]],
            [fl["floor_solves_per_s"]],
            marker="*",
            s=80,
            color="k",
            label="floor of qpjax-2L (FLOP/byte counts)",
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("batch (environments)")
    ax.set_ylabel("solves / s")
    ax.set_xticks(batches)
    ax.set_xticklabels([str(b) for b in batches])
    ax.set_title(f"{payload['environment']['device']}, {payload['environment']['date']}", fontsize=9)
    ax.legend(fontsize=6.5, loc="best")
    ax.grid(True, which="major", alpha=0.3)
    fig.tight_layout()
    out = path.with_suffix(".png")
    fig.savefig(out, dpi=120)
    plt.close(fig)
    print(out)


def main(argv=None):
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args(argv)
    found = sorted(RESULTS.glob("peers_*.json"))
    if not found:
        print("no results/peers_*.json: run benchmarks/peers.py first")
        return 1
    for p in found:
        plot(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())

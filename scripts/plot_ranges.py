#!/usr/bin/python3
"""Plots the ranges set against a solved estimate (ranges.csv, written by
covor-journal solve into its --out directory and by each covor-agent into its
output directory at the end of a mission): each link's innovation (measured
minus predicted) over the mission, the gated ranges marked, and beside it the
innovations' histogram per kind of link. A biased link sits off zero; a noisy
one spreads. Usage: plot_ranges.py DIR (writes DIR/ranges.png)"""
import csv
import os
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from plot_common import run  # noqa: E402


def read_ranges(path):
    """The links of a ranges.csv: {(kind, a, b): [(t, innovation, gated), ...]}."""
    links = {}
    with open(path) as f:
        for row in csv.DictReader(f):
            key = (row["kind"], int(row["a"]), int(row["b"]))
            links.setdefault(key, []).append((float(row["t"]), float(row["innovation"]), row["gated"] == "1"))
    return links


def link_name(key):
    kind, a, b = key
    return "agents %d-%d" % (a, b) if kind == "agent" else "agent %d, anchor %d" % (a, b)


def plot_ranges(csv_path, png_path, title):
    links = read_ranges(csv_path)
    if not links:
        raise ValueError("no range in " + csv_path)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), gridspec_kw={"width_ratios": [3, 1]})
    for row, kind in enumerate(("agent", "anchor")):
        ax, hist = axes[row]
        used = []
        for key in sorted(k for k in links if k[0] == kind):
            pts = links[key]
            ok = [(t, e) for t, e, g in pts if not g]
            gated = [(t, e) for t, e, g in pts if g]
            if ok:
                line, = ax.plot([p[0] for p in ok], [p[1] for p in ok], ".", ms=3,
                                label="%s (%d)" % (link_name(key), len(pts)))
                used += [p[1] for p in ok]
                if gated:
                    ax.plot([p[0] for p in gated], [p[1] for p in gated], "x", ms=5, color=line.get_color())
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel("innovation [m]")
        ax.set_title(("between agents" if kind == "agent" else "to anchors") + " (x: gated)", fontsize=10)
        ax.grid(True, lw=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7, ncol=2, markerscale=2)
        if used:
            hist.hist(used, bins=40, color="0.4")
            used.sort()
            hist.set_title("median %+.3f m, n %d" % (used[len(used) // 2], len(used)), fontsize=9)
        hist.set_xlabel("innovation [m]")
        hist.grid(True, lw=0.3)
    axes[1][0].set_xlabel("swarm time [s]")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)


def main():
    d = sys.argv[1]
    plot_ranges(os.path.join(d, "ranges.csv"), os.path.join(d, "ranges.png"),
                "ranges at the solved estimate: measured - predicted")
    print("wrote", os.path.join(d, "ranges.png"))


if __name__ == "__main__":
    run(main)

#!/usr/bin/python3
"""Plots a covor-replay output directory: the agents' horizontal trajectories
(gray ground truth, orange VO, green +inter, red +inter+anchor), like the
CoVOR-SLAM paper's figure. Usage: plot_replay.py DIR"""
import json
import os
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def load_tum(path):
    xs, zs = [], []
    with open(path) as f:
        for line in f:
            if not line.strip() or line.startswith("#"):
                continue
            v = line.split()
            xs.append(float(v[1]))
            zs.append(float(v[3]))  # KITTI cam0: x right, z forward -> top view x-z
    return xs, zs


def main():
    d = sys.argv[1]
    report = json.load(open(os.path.join(d, "report.json")))
    ids = [a["id"] for a in report["agents"]]
    styles = [("gt", "0.6", "ground truth", 2.5), ("vo", "tab:orange", "VO only", 1.0),
              ("vo_inter", "tab:green", "VO + inter-agent", 1.0),
              ("vo_inter_anchor", "tab:red", "VO + inter-agent + anchor", 1.2)]
    n = len(ids)
    cols = min(n, 4)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.2 * rows), squeeze=False)
    for i, a in enumerate(ids):
        ax = axes[i // cols][i % cols]
        for mode, color, label, lw in styles:
            p = os.path.join(d, mode, "agent_%d.tum" % a)
            if os.path.exists(p):
                x, z = load_tum(p)
                ax.plot(x, z, color=color, lw=lw, label=label)
        anchor = report.get("anchor_G")
        if anchor:
            ax.plot(anchor[0], anchor[2], "k^", ms=8, label="anchor")
        ate = report["agents"][i]["ate_m"]
        ax.set_title("agent %d: ATE vo %.1f m, fused %.2f m" % (a, ate.get("vo", float("nan")),
                                                               ate.get("vo_inter_anchor", float("nan"))),
                     fontsize=9)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("z [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, lw=0.3)
    axes[0][0].legend(fontsize=7, loc="best")
    for j in range(n, rows * cols):
        axes[j // cols][j % cols].axis("off")
    fig.tight_layout()
    out = os.path.join(d, "trajectories.png")
    fig.savefig(out, dpi=110)
    print("wrote", out)


if __name__ == "__main__":
    main()

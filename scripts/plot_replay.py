#!/usr/bin/python3
"""Plots a covor-replay output directory: the agents' horizontal trajectories
(gray ground truth, orange VO, green +inter, red +inter+anchor), like the
CoVOR-SLAM paper's figure; with covor-replay --bound also errors.png, each
agent's position error over time against the information bound's 1-sigma.
Usage: plot_replay.py DIR"""
import json
import os
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from plot_common import load_tum, run  # noqa: E402



def load_rows(path):
    rows = []
    with open(path) as f:
        for line in f:
            if line.strip() and not line.startswith("#"):
                rows.append([float(v) for v in line.split()])
    return rows


def plot_errors(d, ids):
    """Error of the final and the real-time estimate against the bound (1 sigma)."""
    fig, axes = plt.subplots(len(ids), 1, figsize=(8, 2.2 * len(ids)), squeeze=False, sharex=True)
    for i, a in enumerate(ids):
        ax = axes[i][0]
        gt = load_rows(os.path.join(d, "gt", "agent_%d.tum" % a))
        sig = load_rows(os.path.join(d, "vo_inter_anchor_sigma", "agent_%d.txt" % a))
        t0 = gt[0][0]
        for mode, color, label in (("vo_inter_anchor", "tab:red", "final"),
                                   ("vo_inter_anchor_realtime", "tab:purple", "real-time")):
            p = os.path.join(d, mode, "agent_%d.tum" % a)
            if not os.path.exists(p):
                continue
            est = load_rows(p)
            err = [sum((e[k] - g[k]) ** 2 for k in (1, 2, 3)) ** 0.5 for e, g in zip(est, gt)]
            ax.plot([g[0] - t0 for g in gt[:len(err)]], err, color=color, lw=1.0, label=label + " error")
        ax.fill_between([r[0] - t0 for r in sig], 0, [(r[1] ** 2 + r[2] ** 2 + r[3] ** 2) ** 0.5 for r in sig],
                        color="0.8", label="bound, 1 sigma")
        ax.set_ylabel("agent %d [m]" % a)
        ax.grid(True, lw=0.3)
    axes[0][0].legend(fontsize=7, loc="upper left")
    axes[-1][0].set_xlabel("time [s]")
    fig.tight_layout()
    out = os.path.join(d, "errors.png")
    fig.savefig(out, dpi=110)
    print("wrote " + out)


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
    if all(os.path.exists(os.path.join(d, "vo_inter_anchor_sigma", "agent_%d.txt" % a)) for a in ids):
        plot_errors(d, ids)


if __name__ == "__main__":
    run(main)

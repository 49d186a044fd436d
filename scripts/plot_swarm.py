#!/usr/bin/python3
"""Plots a swarm-sim output directory: each agent's own replica against the
ground truth, the ranges at the first agent's final estimate (plot_ranges.py),
and the bandwidth against the number of keyframes compared with the CCM-SLAM
and dSLAM models. Usage: plot_swarm.py DIR"""
import json
import os
import sys

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from plot_common import load_tum, run  # noqa: E402
from plot_ranges import plot_ranges  # noqa: E402



def main():
    d = sys.argv[1]
    r = json.load(open(os.path.join(d, "report.json")))
    ids = [a["id"] for a in r["agents"]]
    fig, ax = plt.subplots(figsize=(7, 6))
    for a in ids:
        gx, gz = load_tum(os.path.join(d, "gt", "agent_%d.tum" % a))
        ax.plot(gx, gz, color="0.6", lw=2.5)
        p = os.path.join(d, "agent_%d" % a, "agent_%d.tum" % a)
        if os.path.exists(p):
            x, z = load_tum(p)
            ax.plot(x, z, lw=1.0, label="agent %d (ATE %.2f m)" % (a, r["agents"][ids.index(a)]["ate_m"]))
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("z [m]")
    ax.set_title("swarm-sim: each agent's own replica (gray: ground truth)")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)
    ax.grid(True, lw=0.3)
    fig.tight_layout()
    fig.savefig(os.path.join(d, "trajectories.png"), dpi=110)
    # The ranges at the first agent's final estimate (the same in every replica).
    for a in ids:
        p = os.path.join(d, "agent_%d" % a, "ranges.csv")
        if os.path.exists(p) and os.path.getsize(p) > 0:
            plot_ranges(p, os.path.join(d, "ranges.png"),
                        "swarm-sim: the ranges at agent %d's final estimate (measured - predicted)" % a)
            break

    if not (r.get("bandwidth") or {}).get("vs_visual_cslam"):
        print("no bandwidth plot: no agent published a keyframe; wrote", os.path.join(d, "trajectories.png"))
        return
    bw = r["bandwidth"]["vs_visual_cslam"]
    n = [c["keyframes"] for c in bw]
    fig, ax = plt.subplots(figsize=(6, 4.5))
    ax.plot(n, [c["ccm_slam_bytes"] / 1e6 for c in bw], "o-", label="CCM-SLAM (model)")
    ax.plot(n, [c["dslam_bytes"] / 1e6 for c in bw], "s-", label="dSLAM (model)")
    ax.plot(n, [c["covor_bytes"] / 1e6 for c in bw], "^-", label="CoVOR (measured)")
    ax.set_yscale("log")
    ax.set_xlabel("keyframes")
    ax.set_ylabel("data sent [MB]")
    ax.set_title("bandwidth against the number of keyframes")
    ax.grid(True, which="both", lw=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(d, "bandwidth.png"), dpi=110)
    print("wrote", os.path.join(d, "trajectories.png"), "ranges.png and bandwidth.png")


if __name__ == "__main__":
    run(main)

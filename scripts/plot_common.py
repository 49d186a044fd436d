"""What the plot scripts share: reading a TUM trajectory for a top view, and
the command line (one output directory; a missing or damaged report is one
line and exit 1, not a traceback)."""
import os
import sys


def load_tum(path):
    """x and z of each pose: KITTI cam0 is x right, z forward, so x-z is the top view."""
    xs, zs = [], []
    with open(path) as f:
        for line in f:
            v = line.split()
            if len(v) == 8 and not line.startswith("#"):
                xs.append(float(v[1]))
                zs.append(float(v[3]))
    return xs, zs


def run(main):
    """Calls main() on sys.argv[1], the output directory."""
    if len(sys.argv) != 2:
        sys.exit("usage: %s OUTPUT_DIR" % sys.argv[0])
    try:
        main()
    except (OSError, ValueError, KeyError) as e:  # a missing or damaged report
        sys.exit("%s: %s: %s" % (os.path.basename(sys.argv[0]), sys.argv[1], e))

"""Compare a trained policy with the paper's hybrid law on the same starts (same as
`enclosing-env compare`).

    python baselines/compare.py --model baselines/models/ppo_n5 --episodes 200 --out runs/compare
"""

import sys

from enclosing_env.cli import main

if __name__ == "__main__":
    sys.exit(main(["compare", *sys.argv[1:]]))

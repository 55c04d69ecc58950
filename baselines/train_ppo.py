"""Train PPO with one policy shared by all robots (same as `enclosing-env train`).

    python baselines/train_ppo.py --timesteps 20000000 --seed 0 --out runs/ppo_s0
"""

import sys

from enclosing_env.cli import main

if __name__ == "__main__":
    sys.exit(main(["train", *sys.argv[1:]]))

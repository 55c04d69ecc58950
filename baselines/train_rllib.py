"""PPO on Ray RLlib, local or on a Ray cluster, then the project's evaluation of the trained
module. A thin wrapper over ``enclosing_env.training.rllib_train`` (needs the ``rllib`` extra).

    python baselines/train_rllib.py --num-env-runners 2 --timesteps 2000000 --out runs/rllib
    python baselines/train_rllib.py --address auto --num-env-runners 16 ...   # on a Ray cluster
"""

from __future__ import annotations

import sys

from enclosing_env.training.rllib_train import main

if __name__ == "__main__":
    sys.exit(main())

"""The observations and actions of tests/data/onboard_actions.npz (tests/test_policies_onboard.py),
recorded with the code before the split into ``policies.onboard`` (commit be8ca7e, where the
components were ``policies.estimator`` and ``policies.safety_filter``). Regenerated with the old code:
    PYTHONPATH=/path/to/old/checkout python tests/data/make_onboard_actions.py tests/data/onboard_actions.npz
"""

import json
import sys

import numpy as np

#: The world of the recorded rollout (4 episodes of 3 s, seed 11, n = 5): every noisy world model at once.
WORLD = dict(n_agents=5, R=3.0, dt=0.1, max_time=3.0, obs_extras=["nearest", "neighbours", "age", "rates"],
             actuator_noise={"delay": 1, "v": 0.1, "omega": 0.1},
             sensor_noise={"d": 0.03, "alpha": 0.03, "psi": 0.03, "dropout": 0.1},
             target_motion={"kind": "random_walk", "speed": 0.3})


def record(path: str) -> None:
    from enclosing_env.core.config import EnclosingConfig
    from enclosing_env.evaluation import evaluate
    from enclosing_env.policies.registry import make_policy

    try:
        from enclosing_env.policies.onboard import Estimator, SafetyFilter
    except ImportError:  # the code before the split
        from enclosing_env.policies.estimator import Estimator
        from enclosing_env.policies.safety_filter import SafetyFilter
    cfg = EnclosingConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in WORLD.items()})

    def law():
        return make_policy("hybrid_smooth", cfg)

    def components():
        return {"sf": SafetyFilter(law(), cfg), "est_sf": Estimator(SafetyFilter(law(), cfg), cfg),
                "est": Estimator(law(), cfg)}

    class Recorder:  # the observations the components meet in a closed loop
        def __init__(self, pol):
            self.pol, self.obs = pol, []

        def reset(self, *rows):
            self.pol.reset(*rows)

        def act(self, o):
            self.obs.append(np.array(o))
            return self.pol.act(o)

    rec = Recorder(components()["est_sf"])
    evaluate(rec, cfg, 4, seed=11, batch_size=4)
    out = {"world": np.array(json.dumps(WORLD)), "obs": np.stack(rec.obs)}  # obs: (T, B, n, dim)
    for name, pol in components().items():
        pol.reset()
        out[name] = np.stack([pol.act(o) for o in out["obs"]])
    np.savez_compressed(path, **out)


if __name__ == "__main__":
    record(sys.argv[1])

"""``python -m enclosing_env.publish``: regenerate the committed result pages under ``docs/``.

This is the one command that writes into ``docs/``; every other command writes under ``runs/``
unless ``--out`` says otherwise. Each job runs the command that made its page, as a user would,
into ``runs/publish/<job>/``, then copies the committed files into ``docs/``:

============  ==========================================================  ======================================
job           command                                                     regenerates
============  ==========================================================  ======================================
observation   ``enclosing-env info --markdown``                           ``docs/observation.md``
paper_gif     ``enclosing-env render --policy hybrid --preset paper …``   ``docs/img/paper.gif``, ``paper_frame.png``
study         ``enclosing-env study``                                     ``docs/study/study.{csv,md,png}``
robustness    ``enclosing-env robustness --model …ppo_n5 --policy …``     ``docs/robustness/*``
compare       ``enclosing-env compare --model …ppo_n5 --seed 7``          ``docs/rl/comparison.{csv,md}``, figures
learned       ``python baselines/evaluate_robust.py sweep …``             ``docs/rl/robustness_learned.png``
leaderboard   ``enclosing-env leaderboard``                               ``docs/leaderboard/*``
learners      ``enclosing-env learners``                                  ``docs/rl/learners.md``, its figure
============  ==========================================================  ======================================

Not regenerated here: ``docs/rl/learning_curve_world.png`` (a training run's figure: ``enclosing-env
train``, then copy its ``learning_curve.png``). The full set takes hours on two cores (study,
robustness and leaderboard dominate); ``--only JOB …`` runs some, ``--list`` prints the plan and
runs nothing.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import shutil
import subprocess
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from .commands._budget import VARIABLE, budget

#: The checkout this package runs from (its docs/ and baselines/).
ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Job:
    """One committed page: the command that makes it and the files that are committed."""

    name: str
    argv: tuple[str, ...]    # after ``enclosing-env`` (or a script path for ``python``); {out}: the staging dir
    dest: str                # the folder under docs/
    files: tuple[str, ...]   # the files of the staging dir that are committed, copied into dest
    script: bool = False     # argv[0] is a Python script under the checkout, not a subcommand
    stdout: str | None = None  # the command prints its page: captured into this file


JOBS: tuple[Job, ...] = (
    Job("observation", ("info", "--markdown"), ".", ("observation.md",), stdout="observation.md"),
    Job("paper_gif", ("render", "--policy", "hybrid", "--preset", "paper", "--every", "40", "--fps", "15", "--psi",
                      "--out", "{out}/paper.gif", "--still", "{out}/paper_frame.png", "--quiet"),
        "img", ("paper.gif", "paper_frame.png")),
    Job("study", ("study", "--out", "{out}", "--fresh", "--quiet"), "study", ("study.csv", "study.md", "study.png")),
    Job("robustness", ("robustness", "--model", "baselines/models/ppo_n5", "--policy", "hybrid", "--policy",
                       "hybrid_smooth", "--episodes", "100", "--seed", "7", "--out", "{out}", "--quiet"),
        "robustness", ("robustness.csv", "robustness.md", "headline.md", "robustness.png")),
    Job("compare", ("compare", "--model", "baselines/models/ppo_n5", "--episodes", "200", "--seed", "7", "--out",
                    "{out}", "--quiet"),
        "rl", ("comparison.csv", "comparison.md", "spacing_error.png", "trajectories_side_by_side.png",
               "learning_curve.png")),
    Job("learned", ("baselines/evaluate_robust.py", "sweep", "--model", "baselines/models/ppo_world", "--model",
                    "baselines/models/ppo_world_estimator", "--noise", "0.01", "0.03", "0.1", "--speeds", "0.1", "0.3",
                    "--merge", "docs/robustness/robustness.csv", "--figure", "{out}/robustness_learned.png",
                    "--out", "{out}"),
        "rl", ("robustness_learned.png",), script=True),
    Job("leaderboard", ("leaderboard", "--workers", "2", "--out", "{out}", "--quiet"), "leaderboard",
        ("leaderboard.csv", "leaderboard.md", "profiles.png", "safe_success.png", "results")),
    Job("learners", ("learners", "--out", "{out}"), "rl", ("learners.md", "learning_curves.png")),
)


def command_line(job: Job, out: Path) -> list[str]:
    """The job's command as a user would type it (with its staging directory)."""
    args = [a.replace("{out}", str(out)) for a in job.argv]
    return ["python", *args] if job.script else ["enclosing-env", *args]


def run_job(job: Job, root: Path = ROOT) -> list[Path]:
    """Run ``job`` in ``root`` (relative paths are the checkout's) into ``root/runs/publish/<job>``,
    then copy its committed files into ``root/docs/<dest>``; returns the files written there."""
    stage = root / "runs" / "publish" / job.name
    stage.mkdir(parents=True, exist_ok=True)
    argv = command_line(job, stage)
    with _chdir(root):
        if job.script:
            subprocess.run([sys.executable, *argv[1:]], check=True)
        else:
            from .cli import main

            buffer = io.StringIO()
            with contextlib.redirect_stdout(buffer) if job.stdout else contextlib.nullcontext():
                status = main(argv[1:])
            if status:
                raise SystemExit(f"publish {job.name}: `{' '.join(argv)}` failed with status {status}")
            if job.stdout:
                (stage / job.stdout).write_text(buffer.getvalue())
    dest = root / "docs" / job.dest
    dest.mkdir(parents=True, exist_ok=True)
    written = []
    for name in job.files:
        if (stage / name).is_dir():  # a folder of files (the leaderboard's results) replaces the committed one
            shutil.rmtree(dest / name, ignore_errors=True)
            written.append(Path(shutil.copytree(stage / name, dest / name)))
            continue
        if not (stage / name).is_file():
            raise SystemExit(f"publish {job.name}: `{' '.join(argv)}` did not write {name}")
        written.append(Path(shutil.copy2(stage / name, dest / name)))
    return written


@contextlib.contextmanager
def _chdir(path: Path) -> Iterator[None]:
    """``contextlib.chdir`` (Python >= 3.11)."""
    before = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(before)


def main(argv: Sequence[str] | None = None) -> int:
    names = [j.name for j in JOBS]
    p = argparse.ArgumentParser(prog="python -m enclosing_env.publish", description=__doc__.split("\n\n")[0])
    p.add_argument("--only", nargs="+", choices=names, metavar="JOB", help=f"run only these jobs ({', '.join(names)})")
    p.add_argument("--list", action="store_true", help="print each job's command and files; run nothing")
    p.add_argument("--root", type=Path, default=ROOT, help="the checkout whose docs/ is regenerated")
    args = p.parse_args(argv)
    if not args.list and budget() is not None and args.root.resolve() == ROOT:
        print(f"publish: error: {VARIABLE}=tiny makes token results; they are not published into "
              f"{ROOT / 'docs'} (unset it, or give --root)", file=sys.stderr)
        return 2
    jobs = [j for j in JOBS if args.only is None or j.name in args.only]
    for job in jobs:
        stage = Path("runs") / "publish" / job.name
        targets = ", ".join(str(Path("docs") / job.dest / f) for f in job.files)
        print(f"{job.name}: {' '.join(command_line(job, stage))}\n  -> {targets}", flush=True)
        if not args.list:
            for path in run_job(job, args.root):
                print(f"  wrote {path}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

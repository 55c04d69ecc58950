"""Experiments on the simulator: the benchmark protocol, its scoring, results files and leaderboard."""

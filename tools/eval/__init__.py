"""`duckiefollow eval`: suites of episodes run with the real services, recorded, scored from ground truth.

    suite.py     suite files (evals/*.yaml): defaults, episodes, a maps x seeds matrix
    runner.py    one episode: a pipeline on the launcher API, the bus recorded while it runs
    episode.py   a recording read back into per-frame tables (truth, lane, targets, commands, ...)
    metrics.py   metrics of one episode and of a suite, from an episode alone (no sim, no bus)
    plots.py     an episode's pictures, and the tracker figures shared with benchmarks/
    clip.py      an episode's worst moment as an annotated GIF
    report.py    an episode's pictures into its folder; runs/NAME/report.md
    compare.py   two runs side by side, worst changes first
    cli.py       the command line
"""

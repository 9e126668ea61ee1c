"""The DOLO dataset: scenes rendered in the real sim, labelled from ground truth.

The generator side (scenes, idrender, labels, generate) runs in the sim's environment
(.venv-sim: numpy 1.23, OpenCV, gym-duckietown); it imports nothing heavier.
"""

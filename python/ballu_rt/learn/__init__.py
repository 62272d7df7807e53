"""Learning the data-driven walking controller of chapter 4: data collection, phase segmentation, state
selection, training and export.

Importing this package is cheap and torch-free: ``features`` is used by the controller on the robot; the
modules that need torch, scikit-learn or MuJoCo import them inside their functions.
"""

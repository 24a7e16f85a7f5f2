"""MERLIN and its baselines: the models trained on gridnav's grid environments.

MERLIN (Bian, Mendez, Hadfield) blends n expert actor-critic heads with attention weights
over Siamese features of the current and target views; the baseline is Zhu et al. 2017's
target-driven actor-critic. The models and the A3C trainer arrive with the trainer issue;
this package is installed alongside ``gridnav`` so that its import path is stable.
"""

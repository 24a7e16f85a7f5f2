"""MERLIN and its baselines: the models trained on gridnav's grid environments.

:mod:`merlin.models` holds MERLIN (Bian, Mendez, Hadfield: n expert actor-critic heads
blended by attention over Siamese features of the current and target views, with a room
classifier) and Zhu et al. 2017's target-driven actor-critic, on one shared extractor.
"""

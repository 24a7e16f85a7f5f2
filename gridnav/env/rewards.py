"""The reward of gridnav's environment (:class:`Rewards`): its terms and their defaults, in
one place for the environment and the trainer's configuration. Imports nothing heavy."""

from dataclasses import dataclass


@dataclass(frozen=True)
class Rewards:
    """Reward terms. r_ter = 10 and p_stp = 0.01 are Zhu et al. 2017's values (a goal is worth
    a thousand steps); p_cr = 0.1 makes a collision cost ten steps, so bumping into walls is
    never a cheap way to wait; p_ter = 1 makes running out of time worse than a long detour."""

    p_stp: float = 0.01
    p_cr: float = 0.1
    r_ter: float = 10.0
    p_ter: float = 1.0
    #: Potential-based shaping (Ng et al. 1999), not in the paper: w·(d(s) − γ·d(s')) more per
    #: step, d the shortest path to the target. It keeps the optimal policy: over an episode it
    #: adds w·d(start) minus the discounted potential where the episode ends. 0: none.
    shaping: float = 0.0
    gamma: float = 0.99

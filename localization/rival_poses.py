"""Rival poses: the few poses over free space, away from the estimate, that fit the recent scans best, and the
evidence that the scans prefer them to the particles.

A filter whose cloud sits in a room's mirror image sees almost every beam agree, so its health says nothing. The
scan prefers the true pose only by a little at each scan, and a handful of random guesses rarely lands near it.
The filter's watch (``recovery_watch_candidates``) therefore keeps the best of its guesses from scan to scan: they
move with the odometry through the motion model, as the particles do, and the next scan scores them with its new
guesses, so a guess near the true pose, once drawn, is kept.

Whether the scans prefer the rivals is a cumulative sum test (Page's CUSUM) on the best rival's lead over the best
particle, per scored beam: the evidence grows by the lead less a drift at each scan and never falls below 0, so
one scan that happens to fit elsewhere (a cluttered room, a map that is wrong here) is forgotten, and a lead that
lasts adds up.
"""

from __future__ import annotations

import numpy as np

KEPT_RIVALS = 20
"""How many rival poses are kept from one scan to the next."""


class RivalPoses:
    """The :data:`KEPT_RIVALS` best-scoring poses so far that are far from the estimate, and the evidence for them.

    Attributes
    ----------
    poses : ndarray, shape (K, 3)
        The rivals, world m, m, rad; K is at most :data:`KEPT_RIVALS`.
    evidence : float
        The cumulative sum of the best rival's lead over the best particle less the drift, per scored beam.
    """

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        """Forget the rivals and the evidence (the particles were placed anew, or the pose is flagged lost)."""
        self.poses = np.zeros((0, 3))
        self.evidence = 0.0

    def keep(self, candidates: np.ndarray, scores: np.ndarray, estimate: np.ndarray, min_distance_m: float) -> float:
        """Keep the best :data:`KEPT_RIVALS` of ``candidates`` ``(C, 3)`` by ``scores`` ``(C,)`` (log-likelihood on
        the scan) among those farther than ``min_distance_m`` (m) from ``estimate`` ``(3,)``; their best score,
        ``-inf`` if none is far enough."""
        far = np.hypot(candidates[:, 0] - estimate[0], candidates[:, 1] - estimate[1]) > min_distance_m
        candidates, scores = candidates[far], scores[far]
        best = np.argsort(scores)[::-1][:KEPT_RIVALS]
        self.poses = candidates[best]
        return float(scores[best[0]]) if best.size else -np.inf

    def weigh_evidence(self, lead_per_beam: float, drift: float, threshold: float) -> bool:
        """Add one scan's ``lead_per_beam`` of the best rival over the best particle, less ``drift``; whether the
        evidence is now above ``threshold``."""
        self.evidence = max(0.0, self.evidence + lead_per_beam - drift)
        return self.evidence > threshold

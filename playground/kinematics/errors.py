"""The playground's exceptions: one root, subclasses that say what went wrong.

Every message names the value that was received and what was expected, so a person
reading a one-line error on the command line (or in the browser) knows what to fix.
"""

from __future__ import annotations


class PlaygroundError(Exception):
    """Root of every error the playground raises on purpose."""


class InvalidInput(PlaygroundError, ValueError):
    """Input of the wrong shape, non-finite, or naming something that does not exist."""


class UnreachableTarget(PlaygroundError):
    """The target lies outside the arm's workspace.

    Attributes:
        miss_m: how far outside the reachable shell the target lies [m].
        reach_m: the radius it missed: the outer reach, or the inner hole's radius [m].
        side: ``"beyond"`` (farther than the outer reach) or ``"inside"`` (in the inner hole).
        result: the :class:`~playground.kinematics.numeric.IKResult` with the closest pose, if any.
    """

    def __init__(self, message: str, *, miss_m: float, reach_m: float, side: str, result=None):
        super().__init__(message)
        self.miss_m = miss_m
        self.reach_m = reach_m
        self.side = side
        self.result = result


class NotConverged(PlaygroundError):
    """A numeric solve stopped without reaching its tolerance; ``result`` holds the last iterate."""

    def __init__(self, message: str, result=None):
        super().__init__(message)
        self.result = result

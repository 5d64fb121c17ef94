"""The one base class of every error that is the user's input, not a bug.

:class:`InputError` names the source (a file, a command-line option), the key inside it and
the reason. Scenario, campaign-spec, counterexample, fuzz-usage and report errors derive from
it; the command line catches this one class, prints the message and exits 2 without a
traceback.
"""

from __future__ import annotations

__all__ = ["InputError"]


class InputError(ValueError):
    """Input that cannot be used: ``str()`` is ``"SOURCE: KEY: REASON"``.

    Parameters
    ----------
    source : str
        The file (or option, or ``"<memory>"``) the input came from; empty when there is none.
    key : str
        The dotted key path inside the source (``"rover.speed"``, ``"obstacles[2].radius"``,
        ``"[noise]"`` for a whole table); empty for the source as a whole.
    reason : str
        What is wrong, with the value seen.
    """

    def __init__(self, source: str, key: str, reason: str) -> None:
        self.source, self.key, self.reason = source, key, reason
        super().__init__(": ".join([*(p for p in (source, key) if p), reason]))

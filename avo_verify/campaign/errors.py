"""The campaign's errors: a bad spec, and a campaign that cannot run as asked."""

from __future__ import annotations

from ..errors import InputError
from ..scenario import ScenarioError

__all__ = ["CampaignError", "ExecutorError", "SpecError"]


class SpecError(ScenarioError):
    """A campaign spec that cannot be used: names the file, the key and the reason."""


class CampaignError(InputError):
    """The campaign cannot run as asked (output directory exists, resume does not match,
    workers keep dying). The CLI reports it and exits 2; ``str()`` is the message."""

    def __init__(self, message: str) -> None:
        super().__init__("", "", message)


class ExecutorError(CampaignError):
    """The executor cannot run the tasks: an unknown ``--executor``, worker processes that
    keep dying, or a task that kills its Dask workers.

    Attributes
    ----------
    restarts : int or None
        Times the local pool broke, when that is the cause.
    unfinished : int or None
        Tasks left unfinished, when the pool broke.
    killed : str or None
        What Dask's ``KilledWorker`` names, when that is the cause.
    """

    def __init__(
        self,
        message: str,
        *,
        restarts: int | None = None,
        unfinished: int | None = None,
        killed: str | None = None,
    ) -> None:
        super().__init__(message)
        self.restarts, self.unfinished, self.killed = restarts, unfinished, killed

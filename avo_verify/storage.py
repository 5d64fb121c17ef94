"""Former home of the campaign store: its names now live in :mod:`avo_verify.campaign`.

Kept only until ``properties/gate`` imports ``CampaignStore`` from ``avo_verify.campaign``;
new code imports from there.
"""

from .campaign.storage import *  # noqa: F403
from .campaign.storage import __all__ as _storage_all
from .campaign.summary import summarize, summarize_method

__all__ = [*_storage_all, "summarize", "summarize_method"]

"""The data layer's error type."""

__all__ = ["OfflineDataError"]


class OfflineDataError(ValueError):
    """A dataset that cannot be used as it is; the message is one line and says why."""

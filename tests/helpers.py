"""Shared test helpers."""


def without_timings(data):
    """``data`` with every key ending in ``_s`` (wall-clock seconds) removed, recursively."""
    if isinstance(data, dict):
        return {k: without_timings(v) for k, v in data.items() if not k.endswith("_s")}
    if isinstance(data, list):
        return [without_timings(v) for v in data]
    return data

"""The checks shared by the rig configurations' ``from_dict`` (plant, sensors, drift).

A sidecar's ``extra.plant`` / ``extra.sensors`` / ``extra.plant.drift`` must hold exactly the
configuration's keys, each value of the documented kind; a message names the configuration
and the key.
"""

from __future__ import annotations

from collections.abc import Iterable

__all__ = ["check_keys", "check_number"]


def check_keys(owner: str, d, names: Iterable[str], optional: Iterable[str] = ()) -> None:
    """Check that ``d`` is a dict holding every key of ``names`` and no other key.

    Args:
        owner: how messages name the reader, e.g. ``"SensorConfig.from_dict"``.
        d: the decoded JSON value.
        names: the required keys.
        optional: further keys that may be present.

    Raises:
        ValueError: ``d`` is not a dict, or a key is missing or unknown (both listed).
    """
    if not isinstance(d, dict):
        raise ValueError(f"{owner}: expected a dict, got {type(d).__name__}")
    names = list(names)
    allowed = set(names) | set(optional)
    missing = [n for n in names if n not in d]
    unknown = sorted(str(k) for k in d if k not in allowed)
    if missing or unknown:
        raise ValueError(f"{owner}: missing key(s) {missing}, unknown key(s) {unknown}")


def check_number(owner: str, key: str, v) -> None:
    """Check that ``v`` is a JSON number (an int or float, not a bool).

    Raises:
        ValueError: naming ``owner`` and ``key``.
    """
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{owner}: key {key!r}: expected a number, got {v!r}")

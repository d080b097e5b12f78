"""What ``torchrun`` put in the environment, read without importing torch (the command line reads it first)."""

from __future__ import annotations

import os


def launch_environment() -> dict[str, int]:
    """``RANK``, ``WORLD_SIZE`` and ``LOCAL_RANK`` as torchrun sets them (0, 1, 0 when unset); a value
    that is not a whole number, or a rank outside the world, is a ValueError naming it."""
    values = {}
    for name, default in (("RANK", 0), ("WORLD_SIZE", 1), ("LOCAL_RANK", 0)):
        text = os.environ.get(name, "").strip()
        try:
            values[name] = int(text) if text else default
        except ValueError:
            raise ValueError(f"{name}={text!r} in the environment is not a whole number: unset it, or launch "
                             "with torchrun") from None
    if values["WORLD_SIZE"] < 1 or (values["WORLD_SIZE"] > 1 and not 0 <= values["RANK"] < values["WORLD_SIZE"]):
        raise ValueError(f"RANK={values['RANK']} and WORLD_SIZE={values['WORLD_SIZE']} in the environment do not "
                         "describe a launch: unset them, or launch with torchrun")
    return values

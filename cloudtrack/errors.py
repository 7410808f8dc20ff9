"""The one error shape for settings a program cannot run with (scenario keys, SITL options,
daemon options): which setting, and why, in the message as "setting: why"."""

from __future__ import annotations


class SettingError(ValueError):
    """A setting the program cannot run with; `key` names it, `why` says what is wrong."""

    def __init__(self, key: str, why: str):
        super().__init__(f"{key}: {why}")
        self.key = key
        self.why = why

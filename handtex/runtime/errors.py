"""Bad input to the inference core: `BadInput` and its kinds, each with a reason that says
what to send instead.

No transport in it: the HTTP door (`service.errors`) answers each kind with its status
(`TooLarge` 413, `UnsupportedImage` 415, any other `BadInput` 422), and the batch door
(`service.batch`) writes the reason into its summary. `NoHandFound` is its own kind because
a batch of photos counts a photo without a hand as done, not failed.
"""

from __future__ import annotations


class BadInput(ValueError):
    """Input the core will not process; `reason` says what to fix."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class TooLarge(BadInput):
    """More bytes or pixels than the configured limit."""


class UnsupportedImage(BadInput):
    """Not an image the core decodes: unknown format, corrupt or truncated, no pixels."""


class NoHandFound(BadInput):
    """A photo asked for one hand in which the detector found none."""

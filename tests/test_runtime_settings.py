"""The core's settings: the front end's detector tiling from the environment, checked."""

import pydantic
import pytest

from handtex.runtime.settings import RuntimeSettings


def test_detector_tiling_from_the_environment(monkeypatch):
    assert RuntimeSettings().detector_tiling == "auto"
    monkeypatch.setenv("HANDTEX_DETECTOR_TILING", "never")
    assert RuntimeSettings().detector_tiling == "never"


def test_a_bad_detector_tiling_is_refused(monkeypatch):
    monkeypatch.setenv("HANDTEX_DETECTOR_TILING", "sometimes")
    with pytest.raises(pydantic.ValidationError, match="detector_tiling"):
        RuntimeSettings()

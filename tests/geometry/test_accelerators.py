"""Tests of :mod:`cartpipe.geometry.accelerators` (optional imports that fall back on libigl)."""

from __future__ import annotations

import pytest

from cartpipe.geometry.accelerators import SWITCH, accelerators_enabled, optional_module


@pytest.mark.parametrize("value", ["off", "OFF", "0", "no", "false"])
def test_the_switch_turns_accelerators_off(monkeypatch, value):
    monkeypatch.setenv(SWITCH, value)
    assert not accelerators_enabled()
    assert optional_module("numpy") is None


def test_an_installed_module_is_returned_and_a_missing_one_is_none(monkeypatch):
    monkeypatch.delenv(SWITCH, raising=False)
    import numpy

    assert accelerators_enabled()
    assert optional_module("numpy") is numpy
    assert optional_module("cartpipe_no_such_accelerator") is None
    assert optional_module("cartpipe_no_such_accelerator") is None

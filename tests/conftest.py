"""Fixtures for the tests that drive the add-on in bpy (they import bpy only when used)."""

import pytest


@pytest.fixture(scope="module")
def registered():
    """The add-on registered for the module's tests, unregistered after them."""
    from tests import scenes

    with scenes.add_on_registered():
        yield


@pytest.fixture
def scene(registered):
    """A fresh empty scene for each test."""
    from tests import scenes

    return scenes.reset()

"""The README's scripting example runs and gives what its comments say."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from addon.solver import Kind

README = Path(__file__).resolve().parents[1] / "README.md"


def _api_example() -> str:
    section = README.read_text(encoding="utf-8").split("## Scripting API", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_scripting_example_gives_what_it_says():
    namespace: dict = {}
    exec(_api_example(), namespace)
    hits = namespace["hits"]
    assert [Kind(k) for k in hits.kind] == [Kind.CROSSING, Kind.TANGENT, Kind.CROSSING]
    np.testing.assert_array_equal(hits.count, [2, 1, 2])
    np.testing.assert_allclose(hits.t, [[2.5, 3.5], [3, np.nan], [4, 6]])
    np.testing.assert_allclose(hits.points, namespace["origins"][:, None, :]
                               + hits.t[:, :, None] * namespace["directions"][:, None, :])

"""The suite's own layout: the multi-process tests run one at a time under pytest-xdist."""

from __future__ import annotations

import pytest

from tests.conftest import PROCESS_GROUP


def _groups(item: pytest.Item) -> set[str]:
    return {
        str(m.args[0] if m.args else m.kwargs.get("name")) for m in item.iter_markers("xdist_group")
    }


def test_every_process_test_is_in_the_serial_group(request: pytest.FixtureRequest) -> None:
    items = request.session.items
    heavy = [i for i in items if i.get_closest_marker("slow") or "process" in i.path.parts]
    if not heavy:
        pytest.skip("run without the multi-process tests: nothing to check")
    assert all(PROCESS_GROUP in _groups(i) for i in heavy)
    light = [i for i in items if i not in heavy]
    assert light and not any(_groups(i) for i in light)

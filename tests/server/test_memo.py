"""The per-version memo of values derived from the pair table (``server.catalog.memo``)."""

from __future__ import annotations

from server.catalog.memo import VersionMemo


def test_a_value_is_computed_once_per_version_and_the_oldest_fall_out():
    memo: VersionMemo[int] = VersionMemo(size=2)
    calls: list[tuple[int, str]] = []

    def compute(version: int, key: str) -> int:
        calls.append((version, key))
        return len(calls)

    assert memo.get(("db", 1), "a", lambda: compute(1, "a")) == 1
    assert memo.get(("db", 1), "a", lambda: compute(1, "a")) == 1  # kept
    assert memo.get(("db", 2), "a", lambda: compute(2, "a")) == 2  # a new version: anew
    assert memo.get(("other", 2), "a", lambda: compute(2, "a")) == 3  # another database
    assert memo.get(("db", 1), "a", lambda: compute(1, "a")) == 4  # fell out (size 2)
    assert calls == [(1, "a"), (2, "a"), (2, "a"), (1, "a")]

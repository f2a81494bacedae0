"""--shard I/N: disjoint, balanced parts that together are the selection."""

from __future__ import annotations

import pytest

from mapgpt_cli.errors import ConfigError
from mapgpt_cli.runs.shards import Shard, parse_shard


@pytest.mark.parametrize("total,count", [(0, 1), (1, 3), (10, 3), (216, 8), (2349, 7)])
def test_parts_are_disjoint_balanced_and_cover_the_selection(total, count):
    items = [f"ep{i}" for i in range(total)]
    parts = [Shard(i, count).select(items) for i in range(1, count + 1)]
    flat = [x for part in parts for x in part]
    assert sorted(flat) == sorted(items) and len(flat) == len(set(flat))
    sizes = [len(p) for p in parts]
    assert max(sizes) - min(sizes) <= 1
    # Deterministic: each part keeps the selection's order.
    for part in parts:
        assert part == sorted(part, key=items.index)


def test_parse_accepts_i_of_n_and_refuses_the_rest():
    assert parse_shard("2/8") == Shard(2, 8) and str(parse_shard(" 1 / 1 ")) == "1/1"
    for bad in ("0/4", "5/4", "1/0", "a/b", "3", "-1/2", "1/2/3"):
        with pytest.raises(ConfigError, match="--shard"):
            parse_shard(bad)

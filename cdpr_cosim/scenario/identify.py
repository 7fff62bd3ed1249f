"""The scenario key ``[controller] identify``: the sway-damping law's on-line identification of its model
(:class:`~cdpr_cosim.model.sway_identify.IdentifySettings`)."""

from __future__ import annotations

from typing import Any

from cdpr_cosim.model.sway_identify import IdentifySettings
from cdpr_cosim.scenario.bounds import MAX_TIME
from cdpr_cosim.scenario.validation import check_keys, expect_integer, expect_number, expect_table

__all__ = ["DEFAULT_COUNT", "parse_identify"]

#: fits of ``identify = true``: at 2, 4, 6 and 8 s of the paper's 10 s move
DEFAULT_COUNT = 4


def parse_identify(value: Any, where: str) -> IdentifySettings:
    """``true`` (:data:`DEFAULT_COUNT` fits, at 2, 4, 6 and 8 s), ``false``, or a table of ``count`` (default
    :data:`DEFAULT_COUNT`), ``start``, ``interval`` [s], ``every`` and ``sample_from`` [s]; ScenarioError naming
    ``where`` and the key otherwise."""
    if isinstance(value, bool):
        return IdentifySettings(count=DEFAULT_COUNT) if value else IdentifySettings()
    table = expect_table(value, where)
    check_keys(table, ("count", "start", "interval", "every", "sample_from"), where)
    d = IdentifySettings()
    return IdentifySettings(
        count=expect_integer(table.get("count", DEFAULT_COUNT), f"{where}.count", 0, 100),
        start=expect_number(table.get("start", d.start), f"{where}.start", positive=True, high=MAX_TIME),
        interval=expect_number(table.get("interval", d.interval), f"{where}.interval", positive=True, high=MAX_TIME),
        every=expect_integer(table.get("every", d.every), f"{where}.every", 1, 1_000_000_000),
        sample_from=expect_number(table.get("sample_from", d.sample_from), f"{where}.sample_from", nonneg=True,
                                  high=MAX_TIME))

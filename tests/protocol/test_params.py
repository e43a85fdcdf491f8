"""The parameter table: every setting of [search], [control] and [failsafe] has one name
that fits MAVLink's 16 characters, values check as the scenario loader checks them, and
the file reads back what it wrote."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol import params as P
from protocol.scenario import ControlGains, FailsafeTimeouts, SearchParams


def test_every_setting_has_one_name_that_fits():
    fields = {
        "search": SearchParams.__struct_fields__,
        "control": ControlGains.__struct_fields__,
        "failsafe": FailsafeTimeouts.__struct_fields__,
    }
    assert {(p.table, p.field) for p in P.PARAMS} == {
        (t, f) for t, names in fields.items() for f in names
    }
    assert len(P.BY_NAME) == len(P.PARAMS)
    prefix = {"search": "SRCH_", "control": "CTL_", "failsafe": "FS_"}
    for p in P.PARAMS:
        assert len(p.name) <= P.NAME_LEN and p.name.isascii() and p.name.upper() == p.name
        assert p.name.startswith(prefix[p.table])


def test_unset_settings_have_their_stand_in_values():
    s = P.Settings()
    assert P.value_of(s, P.BY_NAME["SRCH_LIMIT"]) == 0.0
    assert P.value_of(s, P.BY_NAME["SRCH_PRESCREEN"]) == -1.0
    on = P.with_value(s, "SRCH_PRESCREEN", 1)
    assert on.search.prescreen is True
    assert P.with_value(on, "SRCH_PRESCREEN", -1).search.prescreen is None
    assert P.with_value(s, "SRCH_LIMIT", 7).search.limit == 7


def test_a_pair_is_checked_together():
    s = P.with_values(P.Settings(), {"SRCH_STEP_MIN": 20, "SRCH_STEP_MAX": 30})
    assert (s.search.step_min_m, s.search.step_max_m) == (20, 30)
    with pytest.raises(P.ParamError) as err:
        P.with_value(P.Settings(), "SRCH_STEP_MIN", 20)  # above the default max
    assert err.value.name == "SRCH_STEP_MAX" and err.value.reason == "must be >= 20"


@given(st.dictionaries(st.sampled_from([p.name for p in P.PARAMS if p.unset is None]),
                       st.floats(0.001, 0.999, allow_subnormal=False), max_size=6))  # fmt: skip
def test_the_file_reads_back_what_it_wrote(vals):
    vals = {n: round(v) if P.BY_NAME[n].type != 9 else v for n, v in vals.items()}
    assert P.parse_file(P.format_file(vals)) == pytest.approx(vals)


def test_the_wire_formats_page_names_every_parameter():
    from helpers import ROOT

    page = (ROOT / "protocol" / "README.md").read_text()
    for p in P.PARAMS:
        assert f"`{p.field}` `{p.name}`" in page, p.name

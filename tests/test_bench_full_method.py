"""bench.full_method's variants (ITMConfig overrides by name or spelled out) and bench.cadence /
bench.imitation's report on a tiny instance set."""

from __future__ import annotations

import sys

import pytest

from bench.full_method import VARIANTS, parse_variant


def test_variants_by_name_or_spelled_out() -> None:
    assert parse_variant("noIMVE") == ("noIMVE", VARIANTS["noIMVE"]) == ("noIMVE", {"use_imve": False})
    assert parse_variant("short:e_c=20,features=paper") == ("short", {"e_c": 20, "features": "paper"})
    with pytest.raises(ValueError, match="unknown variant 'bogus'"):
        parse_variant("bogus")
    with pytest.raises(ValueError, match="not FIELD=VALUE"):
        parse_variant("x:e_c")


def test_cadence_report(tmp_path, monkeypatch) -> None:
    from bench import cadence

    monkeypatch.setattr(sys, "argv", ["cadence", "--instances", "4", "--h", "4", "13", "--out", str(tmp_path)])
    cadence.main()
    text = (tmp_path / "cadence_V10.md").read_text()
    assert "| 4 " in text and "| 13 " in text and "4 instances from seed 30000" in text

"""The command line: cases, run, validate, bench, and its errors."""

import json
import os

from jvortex.app.cli import main


def test_cases_lists_every_case(capsys):
    assert main(["cases"]) == 0
    out = capsys.readouterr().out
    for name in ("taylor-green", "lamb-oseen", "decaying-turbulence", "vortex-merger"):
        assert name in out


def test_run_writes_h5_and_png(tmp_path, capsys):
    out = tmp_path / "tg.h5"
    rc = main(["run", "taylor-green", "--set", "n=16", "--steps", "4", "--out", str(out), "--no-progress", "--json"])
    assert rc == 0
    summary = json.loads(capsys.readouterr().out)
    assert summary["steps"] == 4
    assert os.path.exists(out) and os.path.exists(tmp_path / "tg.png")


def test_run_refuses_existing_output(tmp_path, capsys):
    out = tmp_path / "tg.h5"
    out.write_bytes(b"")
    assert main(["run", "taylor-green", "--set", "n=16", "--steps", "1", "--out", str(out), "--no-progress"]) == 2
    assert "exists" in capsys.readouterr().err


def test_unknown_case_and_key_are_clear_errors(capsys):
    assert main(["run", "no-such-case"]) == 2
    assert "no-such-case" in capsys.readouterr().err
    assert main(["run", "taylor-green", "--set", "bogus=1"]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "allowed keys" in err
    assert main(["run", "taylor-green", "--set", "n=abc"]) == 2
    err = capsys.readouterr().err
    assert "params.n = 'abc'" in err and "expected int" in err


def test_validate_json_and_exit_status(tmp_path, capsys):
    """The quick conservation validation passes: exit status 0 and every check passed (the exit status 1 of a
    failing check is tests/app/test_quick_checks.py::test_validate_exits_1_when_a_check_fails)."""
    rc = main(["validate", "conservation", "--quick", "--json", "--outdir", str(tmp_path)])
    res = json.loads(capsys.readouterr().out)
    assert res["case"] == "conservation" and len(res["checks"]) == 2
    failed = [c for c in res["checks"] if not c["passed"]]
    assert rc == 0 and res["passed"] and not failed, failed
    assert os.path.exists(res["figure"])


def test_validate_case_without_reference_is_an_error(capsys):
    assert main(["validate", "vortex-merger"]) == 2
    assert "no reference" in capsys.readouterr().err


def test_progress_bar_shows_time_rate_drag_and_cfl(tmp_path, capsys):
    out = tmp_path / "w.h5"
    assert main(["run", "cylinder-wake", "--set", "resolution=8", "--set", "x1=6", "--steps", "40",
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err
    last = err.replace("\r", "\n").strip().splitlines()[-1]
    assert "40/40" in last and ("step/s" in last or "s/step" in last), last
    for key in ("t=", "C_D=", "lcfl="):
        assert key in last, last
    cd = float(last.split("C_D=")[1].split(",")[0])
    assert 0.5 < cd < 5.0, last

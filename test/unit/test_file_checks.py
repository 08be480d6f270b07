"""Every command checks each file it is given first: the file, the line or field, what is allowed.

run_graph used to hand a bad file to the nodes (rcl's "Failed to parse global arguments"
traceback from inside the supervisor); now no node starts for a run that cannot go.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from pulsatile_pump.cli import demo, identify, run_graph, sdcard, waveform_tool
from pulsatile_pump.cli.file_checks import check_files, check_parameters_file
from pulsatile_pump.core.errors import PumpConfigError
from pulsatile_pump.core.paths import config_file

MODEL_HEAD = "/**:\n  ros__parameters:\n    model:\n"


def _write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _refused(main, argv: list[str], capsys) -> str:
    """The command's error text; it must end with code 2 and no traceback."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.strip()
    return err


def test_run_graph_refuses_a_model_that_is_not_yaml_before_any_node_starts(tmp_path, capsys):
    bad = _write(tmp_path, "model.yaml", MODEL_HEAD + "      name: [unclosed\n")
    logs = tmp_path / "logs"
    err = _refused(run_graph.main, ["--model", str(bad), "--no-bag", "--log-dir", str(logs)], capsys)
    assert str(bad) in err and "valid YAML" in err and "line 5" in err
    assert not logs.exists()  # nothing was started, not even a log folder


def _section(node: str, line: str) -> str:
    return f"/**/{node}:\n  ros__parameters:\n    {line}\n"


CASES = {
    "typo": (_section("sim_pump", "blok_size: 50"), ["sim_pump: blok_size", "did you mean block_size"]),
    "out of range": (_section("sim_pump", "block_size: 0"), ["sim_pump: block_size", "[1, 10000]"]),
    "integer for a double": (_section("trajectory_generator", "table_rate_hz: 1000"), ["write 1000.0"]),
    "not a choice": (_section("run_to_run_supervisor", "controller: pid"), ["controller", "ilc"]),
    "outside ros__parameters": ("/**/sim_pump:\n  block_size: 50\n", ["block_size", "ros__parameters"]),
    "mixed list": (_section("sim_pump", "mode: [lockstep, 1]"), ["mode", "one kind"]),
}


@pytest.mark.parametrize("case", CASES)
def test_run_graph_checks_the_parameters_file_against_each_nodes_specs(tmp_path, capsys, case):
    text, names = CASES[case]
    bad = _write(tmp_path, "graph.yaml", text)
    err = _refused(run_graph.main, ["--params", str(bad), "--no-bag", "--log-dir", str(tmp_path)], capsys)
    assert str(bad) in err and f"line {text.count(chr(10))}" in err  # the last line holds the fault
    for name in names:
        assert name in err


def _rig_with(line: str) -> str:
    """The shipped rig file with one more line under rig:."""
    return config_file("sim_rig.yaml").read_text().replace("    rig:\n", f"    rig:\n      {line}\n", 1)


def test_a_key_given_twice_is_refused(tmp_path):
    with pytest.raises(PumpConfigError, match=r"rig.noise_rms_lpm.*line \d+.*once"):
        check_parameters_file(_write(tmp_path, "rig.yaml", _rig_with("noise_rms_lpm: 5.0")))


def test_run_graph_checks_the_rig_and_the_waveform_against_the_model(tmp_path, capsys):
    noisy = config_file("sim_rig.yaml").read_text().replace("noise_rms_lpm: 0.01", "noise_rms_lpm: 5.0")
    rig = _write(tmp_path, "rig.yaml", noisy)
    err = _refused(run_graph.main, ["--rig-config", str(rig), "--no-bag"], capsys)
    assert "rig.noise_rms_lpm" in err and str(rig) in err
    waveform = _write(tmp_path, "w.yaml", "period_s: 1\nmean_lpm: 1.5\nharmonics_lpm: [[0, 0.2]]\n")
    err = _refused(run_graph.main, ["--waveform", str(waveform), "--no-bag"], capsys)
    assert str(waveform) in err and "maximum steady flow" in err


def test_demo_refuses_a_bad_waveform_before_identifying(tmp_path, capsys):
    waveform = _write(tmp_path, "w.yaml", "period_s: -1\nmean_lpm: 1\nharmonics_lpm: []\n")
    out = tmp_path / "demo"
    err = _refused(demo.main, ["--waveform", str(waveform), "--out", str(out)], capsys)
    assert "period_s" in err and str(waveform) in err
    assert not out.exists()


def test_identify_checks_its_programme_and_rig(tmp_path, capsys):
    programme = _write(tmp_path, "id.yaml", "identification: [\n")
    output = ["--output", str(tmp_path / "m")]
    err = _refused(identify.main, ["--sim", "--config", str(programme), *output], capsys)
    assert str(programme) in err and "line" in err
    rig = _write(tmp_path, "rig.yaml", _rig_with("bogus: 1.0"))
    err = _refused(identify.main, ["--sim", "--rig", str(rig), *output], capsys)
    assert "rig.bogus" in err


def test_waveform_tool_and_sdcard_check_model_and_waveform(tmp_path, capsys):
    flat_map = config_file("model.yaml").read_text().replace("p2_per_count: 0.05", "p2_per_count: 0.0")
    model = _write(tmp_path, "m.yaml", flat_map)
    waveform = config_file("waveforms", "fistula_paper.yaml")
    err = _refused(waveform_tool.main, ["check", str(waveform), "--model", str(model)], capsys)
    assert "model.nonlinearity.p2_per_count" in err
    err = _refused(sdcard.main, ["write", "--model", str(model), "--waveform", str(waveform),
                                 "--mode", "paper", "--out", str(tmp_path / "T.TBL")], capsys)
    assert "model.nonlinearity.p2_per_count" in err and not (tmp_path / "T.TBL").exists()


def test_the_shipped_files_pass_as_rcl_types_them():
    for name in ("graph_sim.yaml", "graph_rig.yaml", "model.yaml", "sim_rig.yaml", "identification.yaml"):
        check_parameters_file(config_file(name))
    checked = check_files(
        model=config_file("model.yaml"),
        rig=config_file("sim_rig.yaml"),
        waveform=config_file("waveforms", "fistula_paper.yaml"),
        parameters={config_file("graph_sim.yaml"): ["sim_pump", "run_to_run_supervisor", "bag_recorder"]},
        ros_parameter_files=True,
    )
    assert checked.model.name == "paper" and checked.waveform.period_s == 1.0


def test_scalars_are_typed_as_rcl_types_them(tmp_path):
    text = (
        "/**:\n  ros__parameters:\n    a: '1.0'\n    b: 1e3\n    c: .inf\n    d: yes\n    e: 12\n"
        "    f: [1.5, 2.0]\n    g: 0x10\n"
    )
    params = check_parameters_file(_write(tmp_path, "p.yaml", text))["/**"]
    expected = {"a": "1.0", "b": 1000.0, "c": float("inf"), "d": True, "e": 12, "f": [1.5, 2.0], "g": 16}
    assert params == expected
    with pytest.raises(PumpConfigError, match="top level"):
        check_parameters_file(_write(tmp_path, "q.yaml", "ros__parameters:\n  a: 1\n"))

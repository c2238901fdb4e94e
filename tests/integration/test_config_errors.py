"""Bad input ends in one clear line naming file, line, field, value and a valid example; exit 2."""

import shutil
import subprocess
import sys

import pytest

BASE_LINES = None


def write(tmp_path, configs_dir, body: str, name="bad.yaml"):
    shutil.copy(configs_dir / "base.yaml", tmp_path / "base.yaml")
    path = tmp_path / name
    path.write_text("extends: base.yaml\n" + body)
    return path


CASES = [
    # (id, yaml body, extra CLI args, substrings expected in the message)
    ("misspelt-key", "controller:\n  horizn: 8\n", [], ["bad.yaml:3", "controller.horizn", "did you mean 'horizon'"]),
    # the file's scalar where a section belongs is the file's error, not the --set's that
    # sets inside it (it said "--set simulation.duration_s=5: simulation is not a section")
    ("scalar-section-under-set", "simulation: 5\n", ["--set", "simulation.duration_s=5"],
     ["bad.yaml:2: simulation: 5 is not a section, so --set simulation.duration_s=5 cannot set anything inside it"]),
    # a list item past the end names the list's range (it said only 'no list item 9 to set')
    ("set-past-a-list", "", ["--set", "formation.initial_positions_m.9.0=1"],
     ["--set formation.initial_positions_m.9.0=1: formation.initial_positions_m: no list item 9 to set; the list has "
      "4 items, 0-3 (valid example: formation.initial_positions_m.3.0)"]),
    ("set-inside-a-field", "", ["--set", "simulation.duration_s.x=5"],
     ["--set simulation.duration_s.x=5: simulation.duration_s is not a section"]),
    # an item of a field that is no list names its value and how to set it (it gave no example)
    ("set-item-of-a-number", "", ["--set", "controller.horizon.0=3"],
     ["--set controller.horizon.0=3: controller.horizon: no list item 0 to set: controller.horizon is 6, not a list "
      "(valid example: --set controller.horizon=3)"]),
    # an entry a --set changed inside a list found wrong is the --set's error (it named the
    # list's line in base.yaml)
    ("set-item-found-wrong", "", ["--set", "topology.adjacency.1.1=1"],
     ["--set topology.adjacency.1.1=1: topology.adjacency.1: a_11 = 1 but the diagonal must be 0"]),
    ("set-row-found-wrong", "", ["--set", "formation.initial_positions_m.3=[0,20,5]"],
     ["--set 'formation.initial_positions_m.3=[0,20,5]': formation.initial_positions_m: neighbours 3 and 4 start"]),
    # a study's bad value names its own line (it named the file alone) and the run
    ("grid-bad-value", "grid:\n  controller.horizon: [3, 0]\n", [],
     ["bad.yaml:3: runs[horizon-0]: controller.horizon: Input should be greater than or equal to 1 (got 0)"]),
    ("grid-misspelt-axis", "grid:\n  controller.horizn: [3, 6]\n", [],
     ["bad.yaml:3: runs[horizn-3]: controller.horizn: unknown key; did you mean 'horizon'?"]),
    # a zip item on a line of its own is named at that line (it named the axis)
    ("zip-bad-item", "zip:\n  controller.horizon:\n  - 3\n  - 0\n  simulation.seed: [1, 2]\n", [],
     ["bad.yaml:5: runs[horizon-0_seed-2]: controller.horizon: Input should be greater than or equal to 1 (got 0)"]),
    # two sections on one field: the later replaced the earlier's values under its names
    ("grid-and-draw-on-one-field", "grid:\n  communication.delay_steps: [0, 2]\nmonte_carlo:\n  samples: 2\n"
     "  draws:\n    communication.delay_steps: {integers: [0, 3]}\n", [],
     ["bad.yaml:7: monte_carlo.draws.communication.delay_steps: grid.communication.delay_steps (line 3) varies "
      "communication.delay_steps already: each run would use one value under a name saying the other; vary a field "
      "in one place (valid example: keep grid.communication.delay_steps and remove this one)"]),
    ("zip-seed-and-vary-seed", "zip:\n  simulation.seed: [1, 2]\nmonte_carlo: {samples: 2, vary_seed: true}\n", [],
     ["bad.yaml:4: monte_carlo.vary_seed: zip.simulation.seed (line 3) varies simulation.seed already"]),
    ("samples-all-alike", "monte_carlo: {samples: 5}\n", [],
     ["bad.yaml:2: monte_carlo.samples: 5 samples with neither draws nor vary_seed are the same run each time "
      "(valid example: monte_carlo: {samples: 5, vary_seed: true})"]),
    ("runs-bad-value", "runs:\n  - {name: a, set: {controller.horizon: 3}}\n  - {name: b, set: {controller.horizon: -2}}\n", [],
     ["bad.yaml:4: runs[b]: controller.horizon: Input should be greater than or equal to 1 (got -2)"]),
    # damping alone is the auxiliary law's only without a bandwidth from the variant's preset
    ("damping-without-bandwidth", "controller:\n  aux_damping: 0.5\n", [],
     ["controller.aux_damping", "needs aux_bandwidth_radps as well"]),
    # YAML keeps the last of two equal keys without a word
    ("key-twice", "controller:\n  horizon: 3\n  horizon: 4\n", [],
     ["bad.yaml:4: controller.horizon: given twice in the same section (first at line 3); keep one"]),
    # a value listed twice (it said "two runs share the name 'horizon-3'; give each a distinct name")
    ("grid-value-twice", "grid:\n  controller.horizon: [3, 5, 3]\n", [],
     ["bad.yaml:3: grid.controller.horizon: lists 3 twice; each value of a grid axis is one run (example: grid: "
      "{controller.horizon: [3, 5]})"]),
    ("misspelt-section", "simulaton:\n  dt_s: 0.1\n", [], ["bad.yaml:2", "simulaton", "did you mean 'simulation'"]),
    ("wrong-type", "simulation:\n  duration_s: long\n", [], ["bad.yaml:3", "simulation.duration_s", "(got long)", "valid example: duration_s: 100.0"]),
    ("negative-dt", "simulation:\n  dt_s: -0.1\n", [], ["simulation.dt_s", "greater than 0", "-0.1", "dt_s: 0.1"]),
    ("duration-not-multiple", "simulation:\n  duration_s: 10.05\n", [], ["simulation.duration_s", "not a multiple", "duration_s: 10"]),
    ("bad-variant", "controller:\n  variant: mpc\n", [], ["controller.variant", "'dlmpc'", "(got mpc)", "variant: dlmpc"]),
    ("adjacency-shape", "topology:\n  adjacency: [[0,0,0],[1,0,0],[0,1,0]]\n", [], ["topology.adjacency", "must be 5x5", "3 rows",
     "valid example: adjacency: [[0,0,0,0,0],[1,0,0,0,0],[0,1,0,0,0],[0,0,1,0,0],[0,0,0,1,0]]"]),
    # a ragged matrix names its short row (it said "must be 5x5 ..., got 5x5")
    ("adjacency-ragged", "topology:\n  adjacency: [[0,0,0,0,0],[1,0,0,0],[0,1,0,0,0],[0,0,1,0,0],[0,0,0,1,0]]\n", [],
     ["topology.adjacency.1", "row 1 has 4 entries, needs 5", "valid example"]),
    ("adjacency-diagonal", "topology:\n  adjacency:\n  - [0,0,0,0,0]\n  - [0,1,1,0,0]\n  - [0,1,0,1,0]\n  - [0,0,1,0,1]\n  - [1,0,0,1,0]\n",
     [], ["topology.adjacency.1", "diagonal must be 0"]),
    ("unreachable-agent", "topology:\n  adjacency:\n  - [0,0,0,0,0]\n  - [0,0,0,0,0]\n  - [0,0,0,1,0]\n  - [0,0,1,0,1]\n  - [1,0,0,1,0]\n",
     [], ["agent 1 cannot be reached from the leader"]),
    ("count-mismatch", "formation:\n  initial_positions_m: [[0,-6,5],[0,-5,-5.5],[0,6,-5]]\n", [], ["formation.initial_positions_m", "3 entries", "4 agents",
     "valid example: initial_positions_m: [[0, -6, 6], [0, -6, -6], [0, 6, -6], [0, 6, 6]]"]),
    ("initial-distance", "formation:\n  initial_positions_m: [[0,-6,5],[0,-5,-5.5],[0,6,-5],[0.5,2,-3]]\n", [],
     ["neighbours 3 and 4 start", "m apart", "[10, 15]", "valid example: every neighbour pair between 10 and 15 m apart",
      "initial_positions_m: [[0, -6, 6]"]),
    # .nan and .inf are refused where the config is read (they reached the run and failed, or ran on to NaN results)
    ("nan-gain", "controller:\n  gain_position: .nan\n", [], ["controller.gain_position", "finite number", "gain_position: 9.4"]),
    ("inf-duration", "simulation:\n  duration_s: .inf\n", [], ["simulation.duration_s", "finite number (got .inf)"]),
    ("nan-in-a-union", "observer:\n  a_psi: .nan\n", [], ["observer.a_psi: Input should be a finite number (got .nan)"]),
    ("inf-f1-amplitude", "disturbance:\n  kind: f1\n  f1:\n    amplitude_mps2: .inf\n", [], ["disturbance.f1.amplitude_mps2", "finite"]),
    ("nan-in-a-list", "formation:\n  offsets_m: [[0,-6,.nan],[0,-6,-6],[0,6,-6],[0,6,6]]\n", [], ["formation.offsets_m.0.2", "finite"]),
    ("inf-u-max", "controller:\n  u_max_mps2: .inf\n", [], ["controller.u_max_mps2", "finite"]),
    ("inf-fbar", "disturbance:\n  fbar_mps2: .inf\n", [], ["disturbance.fbar_mps2", "finite", "fbar_mps2: auto"]),
    ("inf-r-max", "safety:\n  r_max_m: .inf\n", [], ["safety.r_max_m", "finite"]),
    # a seed the result file cannot store (it was a traceback when the run wrote its attributes)
    ("seed-beyond-64-bits", "simulation:\n  seed: 18446744073709551616\n", [], ["simulation.seed", "less than or equal to 9223372036854775807"]),
    ("rmin-above-rmax", "safety:\n  r_min_m: 16.0\n", [], ["safety.r_min_m", "must be below R_max"]),
    ("nonpositive-umax", "controller:\n  u_max_mps2: 0\n", [], ["controller.u_max_mps2", "greater than 0", "u_max_mps2: 0.02"]),
    ("achi-not-schur", "observer:\n  a_psi: 1.2\n", [], ["observer.a_psi", "not Schur", "spectral radius"]),
    ("ae-not-schur", "controller:\n  gain_position: -1.0\n", [], ["controller.gain_position", "A_e = A - B K is not Schur",
     "at dt_s = 0.1 s", "valid example: gain_position: 9.4, gain_velocity: 10.4"]),
    # the paper's K is not Schur at dt = 0.2 s: the example is a design that is (it offered the failing K)
    # no gain written: dt_s is named, and the example is a period at which this K holds (or a design that does)
    ("ae-not-schur-at-this-dt", "simulation:\n  dt_s: 0.2\n", [], ["bad.yaml:3: simulation.dt_s: the auxiliary error matrix "
     "A_e = A - B K is not Schur at dt_s = 0.2 s", "valid example: dt_s: 0.1 (or controller.aux_bandwidth_radps: 2)"]),
    # the field that set K is named at its line (it was always gain_position, at the section's line)
    ("ae-not-schur-velocity-gain", "controller:\n  variant: dlmpc\n  gain_velocity: 25.0\n", [],
     ["bad.yaml:4: controller.gain_velocity: the auxiliary error matrix", "valid example: gain_position: 9.4, gain_velocity: 10.4"]),
    ("ae-not-schur-bandwidth", "controller:\n  aux_bandwidth_radps: 30.0\n", [],
     ["bad.yaml:3: controller.aux_bandwidth_radps: the auxiliary error matrix", "valid example: aux_bandwidth_radps: 3.066"]),
    # the radius in a few digits, not fixed-point (a 200-digit number for a huge gain)
    ("ae-not-schur-huge-gain", "controller:\n  gain_position: 1.0e+200\n", [], ["(spectral radius 5e+197 >= 1)"]),
    ("gain-given-twice", "controller:\n  gain_position: 9.4\n  aux_bandwidth_radps: 3.066\n", [],
     ["controller.aux_bandwidth_radps", "second time", "gain_position", "aux_bandwidth_radps: 3.066 alone"]),
    ("q-not-pd", "controller:\n  Q: -1.0\n", [], ["controller.Q", "not positive definite"]),
    ("q-not-symmetric", "controller:\n  R: [[1,0.5,0],[0,1,0],[0,0,1]]\n", [], ["controller.R", "not symmetric"]),
    ("q-bad-shape", "controller:\n  Q: [1, 2, 3]\n", [], ["controller.Q", "6 numbers"]),
    # the rules on the controller's fields live here alone (not in MPCSettings)
    ("r-not-pd", "controller:\n  R: 0.0\n", [], ["controller.R", "not positive definite", "R: 1.0"]),
    ("bad-contraction", "controller:\n  contraction: worst\n", [], ["bad.yaml:3", "controller.contraction", "(got worst)"]),
    ("bad-on-infeasible", "controller:\n  on_infeasible: stop\n", [], ["controller.on_infeasible", "(got stop)"]),
    ("bad-solver", "controller:\n  solver: osqp\n", [], ["controller.solver", "(got osqp)", "'ipm'"]),
    ("nonpositive-relax-penalty", "controller:\n  relax_penalty: 0\n", [], ["controller.relax_penalty", "greater than 0"]),
    ("ipopt-paper-problem-only", "controller:\n  variant: dlmpc-certified\n  solver: ipopt\n", [],
     ["controller.solver", "paper's problem only", "solver: ipm"]),
    ("set-bad-plant", "", ["--set", "simulation.plant=nett"], ["--set simulation.plant=nett: simulation.plant", "'discrete'", "(got nett)"]),
    ("set-unknown-key", "", ["--set", "controller.horizon_steps=3"], ["controller.horizon_steps", "did you mean 'horizon'"]),
    ("set-malformed", "", ["--set", "controller.horizon"], ["expected dotted.key=value"]),
    ("yaml-syntax", "controller:\n  horizon: [6\n", [], ["bad.yaml:", "YAML syntax error"]),
    # an unclosed [ was reported at the next line alone, without a valid example
    ("yaml-unclosed-bracket", "simulation:\n  duration_s: 30\n  dt_s: [0.1\ncontroller: {}\n", [],
     ["bad.yaml:5: YAML syntax error: expected ',' or ']', but got ':' (in the flow sequence opened at line 4); "
      "valid example: dt_s: 0.1"]),
    ("yaml-bad-indent", "simulation:\n  duration_s: 30\n dt_s: 0.1\n", [],
     ["bad.yaml:4: YAML syntax error: expected <block end>, but found '<block mapping start>' (in the block mapping "
      "that starts at line 1); valid example: `  dt_s: 0.1` (indented as the line before it)"]),
    ("yaml-key-without-colon", "simulation:\n  duration_s: 30\n  dt_s\ncontroller: {}\n", [],
     ["bad.yaml:5: YAML syntax error: could not find expected ':' (in the key that starts at line 4); "
      "valid example: dt_s: 0.1"]),
    ("yaml-unclosed-brace", "simulation: {duration_s: 30\ncontroller: {}\n", [],
     ["bad.yaml:3: YAML syntax error: expected ',' or '}', but got ':' (in the flow mapping opened at line 2); "
      "valid example: `  key: value`"]),
    # a tab, a line indented too deep and a key without its colon say so, with the line as it should read
    ("yaml-tab", "simulation:\n\tdt_s: 0.1\n", [],
     ["bad.yaml:3: YAML syntax error: found character '\\t' that cannot start any token (YAML indents with spaces, "
      "not tabs); valid example: `  dt_s: 0.1` (spaces)"]),
    ("yaml-too-deep", "simulation:\n  duration_s: 10\n    dt_s: 0.1\n", [],
     ["bad.yaml:4: YAML syntax error: mapping values are not allowed here (a line indented deeper than the one before "
      "it, or a ': ' in a value that needs quotes); valid example: `  dt_s: 0.1` (indented as the line before it)"]),
    ("yaml-no-colon-then-a-key", "simulation:\n  duration_s 10\n  dt_s: 0.1\n", [],
     ["bad.yaml:3: YAML syntax error: 'duration_s' has no ': ' after it, so YAML reads on into line 4; valid example: "
      "duration_s: 10"]),
    ("no-colon-alone", "simulation:\n  duration_s 10\n", [],
     ["bad.yaml:2: simulation: 'duration_s 10' is a key without its colon; valid example: duration_s: 10"]),
    ("net-needs-four", "formation:\n  offsets_m: [[0,-6,6],[0,6,6]]\n  initial_positions_m: [[0,-6,5],[0,6,5]]\n"
     "topology:\n  adjacency: [[0,0,0],[1,0,1],[0,1,0]]\nsimulation:\n  plant: net\n", [], ["simulation.plant", "4 spacecraft, got 2"]),
    ("theorem1-infeasible", "safety:\n  tightening: theorem1\n", [], ["safety.tightening", "Theorem 1 fails", "delta1"]),
    ("sum-without-components", "disturbance:\n  kind: sum\n", [], ["disturbance.components", "components: [f2, constant]"]),
    ("tightening-empties-set", "safety:\n  tightening: 3.0\n", [], ["safety.tightening", "empties the safe set"]),
    # R_min + 2.5 = R_max - 2.5: one distance left; refused here, not first when the run is built
    ("tightening-leaves-one-distance", "safety:\n  tightening: 2.5\n", [], ["safety.tightening", "leaves one distance"]),
    ("net-cable-starts-stretched", "simulation:\n  plant: net\nnet:\n  cable_length_m: 2.0\n", [],
     ["bad.yaml:5", "net.cable_length_m", "would start stretched", "valid example: cable_length_m: 2.25"]),
    ("net-substep-above-limit", "simulation:\n  plant: net\nnet:\n  substep_s: 0.001\n", [],
     ["bad.yaml:5", "net.substep_s", "exceeds the stability limit"]),
    ("negative-delay", "communication:\n  delay_steps: -1\n", [], ["communication.delay_steps", "greater than or equal to 0"]),
    # a required field (no default) and a null-default one take a value they accept as the
    # example (the first ended in a traceback, the second showed the field's description)
    ("custom-term-without-kind", "reference:\n  name: custom\n  x:\n  - coeffs: [0.0, 1.0]\n", [],
     ["bad.yaml:5: reference.x.0.kind: Field required; valid example: kind: poly"]),
    ("custom-term-bad-kind", "reference:\n  name: custom\n  x:\n  - kind: sine\n", [],
     ["bad.yaml:5: reference.x.0.kind", "(got sine); valid example: kind: poly"]),
    ("aux-state-bad", "controller:\n  aux_state: x\n", [], ["controller.aux_state", "valid example: aux_state: observer"]),
    # a file's value is echoed as typed, as a --set's is (it said "(got True)" for yes)
    ("file-value-as-typed", "controller:\n  horizon: yes\n", [], ["bad.yaml:3: controller.horizon: a yes/no value", "(got yes)"]),
    # a yes/no among numbers is that entry, at its line (it was the whole list, at the list's line)
    ("bool-in-a-list", "formation:\n  offsets_m:\n  - [0, -6, 6]\n  - [0, -6, -6]\n  - [0, 6, -6]\n  - [0, 6, no]\n", [],
     ["bad.yaml:7: formation.offsets_m.3.2: a yes/no value", "(got no)"]),
    # ... and a --set's, the --set (it was blamed on base.yaml's list)
    ("set-bool-in-a-list", "", ["--set", "formation.initial_positions_m.0=[0, true, 1]"],
     ["--set 'formation.initial_positions_m.0=[0, true, 1]': formation.initial_positions_m.0.1: a yes/no value",
      "(got true)"]),
]


def test_every_field_has_a_concrete_example():
    """Each field of the schema, at any depth, offers a value as its example, not its description."""
    from tsnr_cli.config.loading import _example, _first_model
    from tsnr_cli.config.schema import ExperimentConfig

    def walk(model, prefix=()):
        for name, fld in model.model_fields.items():
            yield prefix + (name,)
            sub = _first_model(fld.annotation)
            if sub is not None:
                yield from walk(sub, prefix + (name,))

    locs = list(walk(ExperimentConfig))
    assert len(locs) > 100
    for loc in locs:
        example = _example(loc)
        assert example.startswith(f"{loc[-1]}: ") and "<" not in example, (loc, example)


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
def test_bad_config_is_one_clear_line(case, tmp_path, configs_dir, cli):
    _, body, extra, expected = case
    path = write(tmp_path, configs_dir, body)
    code, out, err = cli("validate", path, *extra)
    assert code == 2, (out, err)
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1, err
    msg = lines[0]
    assert msg.startswith("tsnr: error: ")
    assert "Traceback" not in err
    for piece in expected:
        assert piece in msg, f"{piece!r} not in {msg!r}"


def test_a_yaml_syntax_error_of_an_audit_file_names_where_its_construct_opened(tmp_path, cli):
    """Audit files are read by the same loader as configs, and say the same."""
    path = tmp_path / "audit.yaml"
    path.write_text("claims: [1, 2\naxes: {}\n")
    code, out, err = cli("audit", path)
    assert code == 2 and err.strip() == (f"tsnr: error: {path}:2: YAML syntax error: expected ',' or ']', but got ':' "
                                         "(in the flow sequence opened at line 1); valid example: `  key: value`")


def test_field_errors_name_the_file_and_line(tmp_path, configs_dir, cli):
    path = write(tmp_path, configs_dir, "\n\ncontroller:\n  horizon: 0\n")
    code, _, err = cli("validate", path)
    assert code == 2
    assert f"{path}:5: controller.horizon" in err
    assert "valid example: horizon: 6" in err


def test_extends_cycle_is_refused(tmp_path, cli):
    (tmp_path / "a.yaml").write_text("extends: b.yaml\n")
    (tmp_path / "b.yaml").write_text("extends: a.yaml\n")
    code, _, err = cli("validate", tmp_path / "a.yaml")
    assert code == 2 and "cycle" in err and "a.yaml -> b.yaml -> a.yaml" in err


def test_extends_missing_parent(tmp_path, cli):
    (tmp_path / "a.yaml").write_text("extends: nowhere.yaml\n")
    code, _, err = cli("validate", tmp_path / "a.yaml")
    assert code == 2 and "a.yaml:1: extends: 'nowhere.yaml' not found" in err


def test_missing_config_file(tmp_path, cli):
    code, _, err = cli("run", tmp_path / "nope.yaml")
    assert code == 2 and "no such config file" in err and "example: tsnr run configs/f3.yaml" in err


def test_an_audit_file_given_as_an_experiment_config_is_named_as_such(configs_dir, cli):
    # tsnr validate configs/paper/*.yaml said "claims: unknown key; valid keys here: name, ..."
    audit = configs_dir / "paper" / "audit.yaml"
    for command in ("validate", "run", "check"):
        code, _, err = cli(command, audit)
        assert code == 2
        assert err.strip() == (f"tsnr: error: {audit}: an audit file, not an experiment config; `tsnr audit {audit}` "
                               "runs it, and this command takes an experiment config (example: configs/f3.yaml)")


def test_error_from_a_real_process_has_no_traceback(tmp_path, configs_dir):
    path = write(tmp_path, configs_dir, "controller:\n  horizn: 8\n")
    proc = subprocess.run([sys.executable, "-m", "tsnr_cli.cli", "run", str(path)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert "did you mean 'horizon'" in proc.stderr


def test_chained_extends_and_set_override(tmp_path, configs_dir, cli):
    shutil.copy(configs_dir / "base.yaml", tmp_path / "base.yaml")
    (tmp_path / "mid.yaml").write_text("extends: base.yaml\ncontroller:\n  horizon: 9\ndisturbance:\n  kind: f2\n")
    (tmp_path / "top.yaml").write_text("extends: mid.yaml\ncontroller:\n  variant: dmpc\n")
    from tsnr_cli.config.loading import load_experiment

    cfg = load_experiment(tmp_path / "top.yaml", ["disturbance.kind=f1", "formation.initial_positions_m.0=[0,-6,5.5]"])
    assert cfg.controller.horizon == 9 and cfg.controller.variant == "dmpc"
    assert cfg.disturbance.kind == "f1"
    assert cfg.formation.initial_positions_m[0] == [0, -6, 5.5]
    assert cfg.simulation.dt_s == 0.1  # from base
    assert cfg.name == "top"


@pytest.mark.parametrize("content, expected", [
    (b"", "empty config (no settings); to run the defaults, write `extends: base.yaml`"),
    (b"# only a comment\n\n", "empty config (no settings)"),
    (b"simulation:\n  dt_s: 0.1\x00\n", "not a text file (a NUL byte at byte 23)"),
    (b"\x7fELF\x02\x01\x01\x00\x00\x00" + bytes(range(256)), "not a text file"),
    (b"simulation:\n  dt_s: 0.1 # \xe9t\xe9\n", "not UTF-8 text (byte 26 is 0xe9)"),
    (b"\x89HDF\r\n\x1a\n" + bytes(64), "a result file (HDF5), not a config"),
], ids=["empty", "comments-only", "nul-byte", "binary", "latin-1", "result-file"])
def test_config_that_is_not_text_is_one_line(content, expected, tmp_path, configs_dir, cli):
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(content)
    child = tmp_path / "child.yaml"
    child.write_text("extends: bad.yaml\nsimulation:\n  duration_s: 1\n")
    for config in (bad, child):  # directly and reached through extends:
        code, _, err = cli("validate", config)
        assert code == 2, err
        assert err.count("\n") == 1 and f"{bad}: {expected}" in err and "Traceback" not in err


def test_utf8_byte_order_mark_is_text(tmp_path, configs_dir, cli):
    shutil.copy(configs_dir / "base.yaml", tmp_path / "base.yaml")
    cfg = tmp_path / "bom.yaml"
    cfg.write_bytes("\ufeffextends: base.yaml\nsimulation:\n  duration_s: 3\n".encode())
    code, out, err = cli("validate", cfg)
    assert code == 0 and "3 s at dt 0.1 s" in out, err


@pytest.mark.parametrize("args, expected", [
    (["sweep", "SWEEP", "--jobs", "0"],
     "tsnr: error: Invalid value for '--jobs' / '-j': Input should be greater than or equal to 1, e.g. --jobs 1 "
     "(see `tsnr sweep --help`)"),
    (["run", "--jbos", "2", "CONFIG"], "tsnr: error: No such option: --jbos (Possible options: --jobs) "
                                       "(see `tsnr run --help`)"),
    (["run"], "tsnr: error: Missing argument 'config' (see `tsnr run --help`)"),
])
def test_command_line_usage_errors_are_one_line(args, expected, configs_dir, cli):
    """Bad options and arguments get the one-line form of every other bad input, not click's
    usage block or box."""
    paths = {"SWEEP": configs_dir / "sweeps" / "seeds_f1.yaml", "CONFIG": configs_dir / "f3.yaml"}
    code, out, err = cli(*(paths.get(a, a) for a in args))
    assert code == 2
    assert err.strip() == expected and out == ""


def test_no_arguments_still_show_the_help(cli):
    code, out, err = cli()
    assert code == 2 and "Usage:" in out + err and "tsnr: error" not in out + err


def test_other_click_errors_are_one_line_too():
    """click's errors other than usage errors (a file argument it cannot open, ...) keep their
    exit status and get the same one line."""
    import typer
    from typer.testing import CliRunner

    from tsnr_cli.cli import _Group

    click_exception = next(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException")
    app = typer.Typer(cls=_Group, name="tsnr")

    @app.command()
    def fails():
        raise click_exception("cannot open x.h5")

    @app.command()
    def other():
        pass

    res = CliRunner().invoke(app, ["fails"])
    assert res.exit_code == 1 and res.stderr == "tsnr: error: cannot open x.h5\n"


def test_a_warning_points_at_what_the_user_set(tmp_path, configs_dir, cli):
    """The disturbance-above-u_max warning named base.yaml's disturbance line when the user's
    own file (or --set) had lowered u_max: it names the nearest of the fields it is about."""
    path = write(tmp_path, configs_dir, "disturbance:\n  kind: f3\ncontroller:\n  u_max_mps2: 0.001\n", "low.yaml")
    code, _, err = cli("validate", path)
    assert code == 0 and err.startswith(f"tsnr: warning: {path}:5: controller.u_max_mps2: the disturbance's own bound")
    code, _, err = cli("validate", configs_dir / "f3.yaml", "--set", "controller.u_max_mps2=0.001")
    assert code == 0 and err.startswith("tsnr: warning: --set controller.u_max_mps2=0.001: controller.u_max_mps2: ")


def test_a_set_of_a_field_the_study_varies_is_refused_and_its_axis_can_be_set_instead(configs_dir, cli):
    """--set controller.variant=dmpc on a grid over the variant made four dmpc runs named after
    four variants; the grid's own axis is what to change, and a dotted axis name under grid is
    one key (it used to be split into nested sections)."""
    code, out, err = cli("validate", configs_dir / "compare.yaml", "--set", "controller.variant=dmpc")
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1
    assert "varies controller.variant between its runs (grid)" in err
    assert "valid example: --set 'grid.controller.variant=[...]'" in err
    code, out, err = cli("validate", configs_dir / "compare.yaml", "--set", "grid.controller.variant=[dmpc, auxiliary]")
    assert code == 0, err
    assert ["compare-variant-dmpc", "compare-variant-auxiliary"] == [
        line.split()[2].rstrip(":") for line in out.strip().splitlines()]
    code, out, err = cli("validate", configs_dir / "sweeps" / "seeds_f1.yaml", "--set", "simulation.seed=3")
    assert code == 2 and "(monte_carlo, vary_seed)" in err and "monte_carlo.vary_seed=false" in err
    code, out, err = cli("validate", configs_dir / "sweeps" / "seeds_f1.yaml", "--set", "monte_carlo.vary_seed=false",
                         "--set", "simulation.seed=3", "--set", "monte_carlo.samples=1")
    assert code == 0, err
    # a field no run sets is an ordinary override
    code, out, err = cli("validate", configs_dir / "compare.yaml", "--set", "controller.horizon=4")
    assert code == 0 and out.count("N=4") == 3      # the three MPC variants (the auxiliary law has no horizon)


@pytest.mark.parametrize("setting, field", [("controller.horizon=yes", "controller.horizon"),
                                            ("controller.u_max_mps2=on", "controller.u_max_mps2"),
                                            ("simulation.duration_s=true", "simulation.duration_s"),
                                            ("formation.initial_positions_m.0=[0, true, 1]", "formation.initial_positions_m.0.1")])
def test_a_yes_no_value_is_not_taken_as_a_number(configs_dir, cli, setting, field):
    """YAML reads yes/on/true as booleans, which pydantic took as 1: horizon: yes ran with N = 1."""
    code, out, err = cli("validate", configs_dir / "f3.yaml", "--set", setting)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert f"{field}: a yes/no value where a number is expected" in err and "valid example" in err


YES_NO = ("a yes/no value where a number is expected (YAML reads yes, no, on, off, true and false as booleans)")


@pytest.mark.parametrize("config, setting, says", [
    ("f1.yaml", "simulation.duration_s=yes", f"--set simulation.duration_s=yes: simulation.duration_s: {YES_NO} "
     "(got yes); valid example: duration_s: 100.0"),
    ("f1.yaml", "simulation.duration_s=off", f"--set simulation.duration_s=off: simulation.duration_s: {YES_NO} (got off)"),
    ("f1.yaml", "controller.horizon=1e1", "--set controller.horizon=1e1: controller.horizon: a whole number is expected "
     "(YAML reads 1e1 as text, not as a number) (got 1e1); valid example: horizon: 6"),
    ("f1.yaml", "simulation={duration_s: yes}", f"--set simulation.duration_s=yes: simulation.duration_s: {YES_NO} (got yes)"),
    ("f1.yaml", "controller.horizon='1e1'", """--set "controller.horizon='1e1'": controller.horizon: """),
    ("f1.yaml", "controller.horizon=", "--set controller.horizon=: controller.horizon: Input should be a valid integer "
     "(got nothing)"),
    ("f1.yaml", "a..b=3", "--set a..b=3: expected dotted.key=value"),
    ("sweeps/seeds_f1.yaml", "grid.controller.horizon=[3, yes]", f"controller.horizon: {YES_NO} (got yes)"),
])
def test_a_set_value_is_echoed_as_typed(configs_dir, cli, config, setting, says):
    """--set simulation.duration_s=yes said '--set simulation.duration_s=True: ... (got True)',
    and --set controller.horizon=1e1 "--set controller.horizon='1e1'" with pydantic's 'unable to
    parse string as an integer': the message echoes what was typed."""
    code, out, err = cli("validate", configs_dir / config, "--set", setting)
    assert code == 2 and out == "" and len(err.strip().splitlines()) == 1, err
    assert err.startswith("tsnr: error: ") and says in err, err


def test_yes_no_values_stay_booleans_where_a_flag_is_expected(configs_dir, cli):
    code, out, err = cli("validate", configs_dir / "f3.yaml", "--set", "output.record_prediction=yes")
    assert code == 0, err


def test_an_unknown_section_from_set_is_blamed_on_the_set(configs_dir, cli):
    """It was blamed on the config file, which has no such section."""
    code, out, err = cli("validate", configs_dir / "f3.yaml", "--set", "controler.horizon=5")
    assert code == 2 and err.strip() == ("tsnr: error: --set controler.horizon=5: controler: unknown key; "
                                         "did you mean 'controller'?")


def test_collinear_spacecraft_on_the_net_plant_name_the_positions_and_a_valid_example(configs_dir, tmp_path, cli):
    cfg = tmp_path / "line.yaml"
    cfg.write_text(f"extends: {configs_dir / 'f3.yaml'}\nformation:\n"
                   "  initial_positions_m: [[0,0,0],[0,12,0],[0,24,0],[0,36,0]]\n")
    code, out, err = cli("validate", cfg)
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert f"{cfg}:3: formation.initial_positions_m:" in err and "[0.0, 36.0, 0.0]]" in err
    assert "valid example: initial_positions_m: [[0, -6, 5]" in err


def test_a_mapping_for_a_section_sets_its_entries_and_keeps_the_rest(configs_dir, cli):
    """--set 'simulation={duration_s: 2}' replaced the section: f3's net plant became the
    default discrete one, silently."""
    from tsnr_cli import load_config, with_changes

    code, out, err = cli("validate", configs_dir / "f3.yaml", "--set", "simulation={duration_s: 2}")
    assert code == 0 and "plant net, 2 s" in out, out + err
    cfg = with_changes(load_config(configs_dir / "f3.yaml"), {"simulation": {"duration_s": 2}})
    assert (cfg.simulation.plant, cfg.simulation.duration_s) == ("net", 2.0)
    code, out, err = cli("validate", configs_dir / "f3.yaml", "--set", "simulation={duration_s: 2, plantt: net}")
    assert code == 2 and "simulation.plantt: unknown key; did you mean 'plant'?" in err


@pytest.mark.parametrize("setting, says", [
    ("monte_carlo.samples=yes", "--set monte_carlo.samples=yes: monte_carlo.samples: must be a positive integer"),
    ("monte_carlo.seed=yes", "monte_carlo.seed: must be an integer"),
    ("monte_carlo.vary_seed=5", "monte_carlo.vary_seed: must be true or false"),
    ("monte_carlo.draws.formation.initial_positions_m.3.0={uniform: [yes, 1]}", "uniform takes two numbers"),
    ("grid.disturbance.f1.amplitude_mps2=0.003", "--set grid.disturbance.f1.amplitude_mps2=0.003: grid.disturbance"),
])
def test_a_studys_own_fields_refuse_yes_no_and_name_the_set(configs_dir, cli, setting, says):
    """samples: yes ran one sample, seed: yes seed 1; a bad grid axis from --set was blamed on the file."""
    code, out, err = cli("validate", configs_dir / "sweeps" / "seeds_f1.yaml", "--set", setting)
    assert code == 2 and says in err, err


def test_the_input_bound_warning_of_a_resolved_config_points_at_u_max(configs_dir, tmp_path, cli):
    """A resolved config (tsnr show --config) sets every field in one file: the warning pointed
    at the unused disturbance.constant.value_mps2 line, not at u_max."""
    from tsnr_cli.config.loading import dump_config, load_study

    spec = load_study(configs_dir / "f3.yaml", ["controller.u_max_mps2=0.001"])[0]
    path = tmp_path / "resolved.yaml"
    path.write_text(dump_config(spec.config))
    line = next(n for n, text in enumerate(path.read_text().splitlines(), 1) if "u_max_mps2: 0.001" in text)
    code, out, err = cli("validate", path)
    assert code == 0 and f"tsnr: warning: {path}:{line}: controller.u_max_mps2: the disturbance's own bound" in err


def test_validate_of_several_files_checks_every_one(tmp_path, configs_dir, cli):
    # it stopped at the first bad file: the ones after it were never checked
    bad1 = write(tmp_path, configs_dir, "controller:\n  horizn: 3\n", "bad1.yaml")
    bad2 = write(tmp_path, configs_dir, "controller:\n  horizon: 0\n", "bad2.yaml")
    code, out, err = cli("validate", configs_dir / "f1.yaml", bad1, bad2, configs_dir / "f2.yaml")
    assert code == 2
    assert [ln.split(":")[0] for ln in err.splitlines() if ln.startswith("tsnr: error")] == ["tsnr"] * 2
    assert "bad1.yaml:3: controller.horizn" in err and "bad2.yaml:3: controller.horizon" in err
    assert "f1.yaml: ok" in out and "f2.yaml: ok" in out

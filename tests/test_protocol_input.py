"""Protocol loading is bounded: every bad input is one short ProtocolError line, exit 2."""

from __future__ import annotations

import string

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from vprbench.cli import main
from vprbench.errors import ProtocolError
from vprbench.protocol import SEED_MAX
from vprbench.protocol_input import MAX_BYTES, MAX_DEPTH, MAX_NODES, load_yaml
from vprbench.validate import load_protocol

GOOD = "name: t\ndescribers: [raw]\n"


def write(tmp_path, content: str | bytes, name: str = "p.yaml"):
    path = tmp_path / name
    if isinstance(content, bytes):
        path.write_bytes(content)
    else:
        path.write_text(content, encoding="utf-8")
    return path


def cli_error(capsys, *args) -> str:
    """Run the CLI, expect exit 2 and exactly one stderr line without a traceback."""
    code = main([str(a) for a in args])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_a_good_protocol_still_loads(tmp_path):
    protocol = load_protocol(write(tmp_path, GOOD))
    assert protocol.name == "t"


def test_non_utf8_names_the_byte_offset_and_line(tmp_path, capsys):
    data = GOOD.encode() + b"description: caf\xe9\n"
    offset = data.index(b"\xe9")
    line = cli_error(capsys, "validate", write(tmp_path, data))
    assert f"byte offset {offset}" in line and "(line 3)" in line
    assert "UTF-8" in line


def test_utf16_is_refused_and_a_utf8_bom_accepted(tmp_path, capsys):
    assert "not UTF-8" in cli_error(capsys, "validate", write(tmp_path, GOOD.encode("utf-16")))
    assert load_protocol(write(tmp_path, b"\xef\xbb\xbf" + GOOD.encode())).name == "t"


def test_file_size_is_capped_before_reading(tmp_path, capsys):
    big = GOOD + "description: '" + "x" * MAX_BYTES + "'\n"
    line = cli_error(capsys, "validate", write(tmp_path, big))
    assert f"more than the {MAX_BYTES} bytes" in line and len(line) < 300


@pytest.mark.parametrize("depth", [MAX_DEPTH + 1, 500, 5000])
def test_deep_nesting_is_one_line_in_the_file(tmp_path, capsys, depth):
    text = GOOD + "dataset: {params: {x: " + "[" * depth + "]" * depth + "}}\n"
    line = cli_error(capsys, "validate", write(tmp_path, text))
    assert f"nested deeper than {MAX_DEPTH} levels" in line and len(line) < 300


def test_deep_nesting_is_one_line_in_a_set_value_and_a_key_path(tmp_path, capsys):
    path = write(tmp_path, GOOD)
    line = cli_error(capsys, "validate", path, "--set", "dataset.params.x=" + "[" * 500)
    assert "nested deeper" in line and len(line) < 300
    line = cli_error(capsys, "validate", path, "--set", ".".join(["a"] * 500) + "=1")
    assert "key path deeper" in line and len(line) < 300


def test_nesting_up_to_the_limit_is_fine():
    value = load_yaml("x: " + "[" * (MAX_DEPTH - 2) + "]" * (MAX_DEPTH - 2), "<t>")
    depth, node = 0, value["x"]
    while node:
        node, depth = node[0], depth + 1
    assert depth == MAX_DEPTH - 3


def billion_laughs(levels: int = 9) -> str:
    lines = ['a0: &a0 ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, levels):
        refs = ",".join([f"*a{i - 1}"] * 9)
        lines.append(f"a{i}: &a{i} [{refs}]")
    return GOOD + "\n".join(lines) + "\n"


def test_alias_bomb_fails_fast_with_a_short_line(tmp_path, capsys):
    line = cli_error(capsys, "validate", write(tmp_path, billion_laughs()))
    assert f"more than {MAX_NODES} values" in line and len(line) < 300


def test_small_aliases_still_work():
    value = load_yaml("a: &x {margin: 1}\nb: *x\nc: {<<: *x, margin: 2}\n", "<t>")
    assert value == {"a": {"margin": 1}, "b": {"margin": 1}, "c": {"margin": 2}}


def test_recursive_alias_is_refused():
    with pytest.raises(ProtocolError, match="recursive value"):
        load_yaml("a: &x [1, *x]\n", "<t>")


@pytest.mark.parametrize(
    "text, key, line, first",
    [
        ("name: t\nname: u\ndescribers: [raw]\n", "name", 2, 1),
        (GOOD + "localization:\n  h1: 0.5\n  k: 3\n  h1: 0.4\n", "h1", 6, 4),
        (GOOD + "dataset: {params: {a: {b: 1, b: 2}}}\n", "b", 3, 3),
        (GOOD + "losses:\n  - {name: TL, margin: 1}\n  - name: BH\n    name: TL\n", "name", 6, 5),
    ],
)
def test_duplicate_keys_at_any_depth_name_the_key_and_lines(
    tmp_path, capsys, text, key, line, first
):
    msg = cli_error(capsys, "validate", write(tmp_path, text))
    assert f"line {line}: duplicate key '{key}' (first on line {first})" in msg


def test_bad_values_are_never_echoed_in_full(tmp_path, capsys):
    huge = "x" * 20_000
    cases = [
        ("name", huge),  # too long and a bad pattern
        ("seed", huge),
        ("localization.h1", huge),
        ("describers", f"[{huge}]"),
        ("dataset.environment", huge),
        ("dataset.adapter", huge),
        ("losses", f"[{huge}]"),
    ]
    path = write(tmp_path, GOOD)
    for key, value in cases:
        line = cli_error(capsys, "validate", path, "--set", f"{key}={value}")
        assert len(line) < 400, (key, line[:500])
        assert "x" * 80 not in line


def test_environment_resolving_to_a_function_is_one_line(tmp_path, capsys):
    line = cli_error(
        capsys, "validate", write(tmp_path, GOOD), "--set", "dataset.environment=json:loads"
    )
    assert "dataset.environment" in line and "not an EnvironmentSpec" in line


@pytest.mark.parametrize("key", ["seed", "sweep.seeds", "dataset.params.seed"])
@pytest.mark.parametrize("bad", [-1, SEED_MAX + 1, 2**63, 2**64])
def test_seeds_must_fit_the_rngs(tmp_path, capsys, key, bad):
    value = f"[{bad}]" if key == "sweep.seeds" else str(bad)
    line = cli_error(capsys, "validate", write(tmp_path, GOOD), "--set", f"{key}={value}")
    assert key.rpartition(".")[0] in line and "seed" in line


def test_the_largest_seed_is_usable_by_numpy_and_torch(tmp_path):
    import numpy as np
    import torch

    protocol = load_protocol(write(tmp_path, GOOD), [f"seed={SEED_MAX}"])
    np.random.seed(protocol.seed)
    torch.manual_seed(protocol.seed)


def test_name_must_fit_a_file_name(tmp_path, capsys):
    line = cli_error(capsys, "validate", write(tmp_path, GOOD), "--set", "name=" + "a" * 5000)
    assert "name: String should have at most 100 characters" in line and len(line) < 300


@pytest.mark.parametrize(
    "text, message",
    [
        (GOOD + "description: !!binary aGVsbG8=\n", "not plain data"),
        (GOOD + "dataset: {params: {1: a}}\n", "is not a string"),
        (GOOD + "localization: {d: .inf}\n", "not a finite number"),
        (GOOD + "seed: " + "9" * 5000 + "\n", "unreadable value"),
        ("- just\n- a list\n", "mapping at the top level"),
        ("", "empty protocol"),
        ("name: [unclosed\n", "not valid YAML"),
        ("name: t\n\tdescribers: [raw]\n", "not valid YAML"),
    ],
)
def test_other_bad_inputs_are_one_line(tmp_path, capsys, text, message):
    assert message in cli_error(capsys, "validate", write(tmp_path, text))


def test_dates_stay_strings():
    assert load_yaml("description: 2020-01-01\n", "<t>") == {"description": "2020-01-01"}


# ----------------------------------------------------------------------------- properties

FRAGMENTS = [
    "name: t\n",
    "describers: [raw]\n",
    "describers:\n  - ",
    "{name: hog, conf: {cell: 8}}",
    "seed: ",
    "-1",
    "4294967296",
    "1e999",
    ".nan",
    "&a ",
    "*a",
    "[",
    "]",
    "{",
    "}",
    ": ",
    "- ",
    "\n",
    "  ",
    "<<: ",
    "!!binary ",
    "!!python/object:os.system ",
    "'",
    '"',
    "#",
    "%YAML 1.1\n",
    "---\n",
    "...\n",
    "losses: [TL]\n",
    "dataset: {environment: json:loads}\n",
    "localization: {h1: 2}\n",
    "sweep: {seeds: [1, 2]}\n",
    "\t",
    "\x00",
    "é",
    "? ",
    "|\n",
    "9" * 50,
]


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.lists(st.sampled_from(FRAGMENTS), max_size=30))
def test_yamlish_input_only_ever_raises_protocol_error(tmp_path, parts):
    path = write(tmp_path, "".join(parts))
    try:
        load_protocol(path)
    except ProtocolError as exc:
        assert "\n" not in str(exc) and len(str(exc)) < 1000
    except Exception as exc:  # pragma: no cover - the property being tested
        pytest.fail(f"{type(exc).__name__} for {''.join(parts)!r}: {exc}")


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(st.binary(max_size=300))
def test_random_bytes_only_ever_raise_protocol_error(tmp_path, data):
    path = write(tmp_path, data)
    try:
        load_protocol(path)
    except ProtocolError as exc:
        assert "\n" not in str(exc)


JSONISH = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(string.printable, max_size=8),
    lambda children: (
        st.lists(children, max_size=4)
        | st.dictionaries(st.text(string.ascii_letters, max_size=6), children, max_size=4)
    ),
    max_leaves=20,
)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.dictionaries(
        st.sampled_from(["name", "seed", "describers", "losses", "dataset", "sweep", "x"]),
        JSONISH,
        max_size=5,
    )
)
@pytest.mark.slow
def test_random_documents_only_ever_raise_protocol_error(tmp_path, doc):
    path = write(tmp_path, yaml.safe_dump(doc))
    try:
        load_protocol(path, ["describers=[raw]"] if "describers" not in doc else [])
    except ProtocolError as exc:
        assert "\n" not in str(exc)


@settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    st.lists(
        st.tuples(
            st.lists(
                st.sampled_from(["name", "seed", "dataset", "params", "0", "describers", "x", ""]),
                min_size=1,
                max_size=4,
            ),
            st.lists(st.sampled_from(FRAGMENTS), max_size=6),
        ),
        max_size=4,
    )
)
def test_random_overrides_only_ever_raise_protocol_error(tmp_path, sets):
    path = write(tmp_path, GOOD)
    overrides = [".".join(key) + "=" + "".join(value) for key, value in sets]
    try:
        load_protocol(path, overrides)
    except ProtocolError as exc:
        assert "\n" not in str(exc)


# ----------------------------------------------------------------------------- mutations
# Each case below once escaped as a traceback (exit 1) or broke the one-line contract;
# found by mutating the shipped protocols. validate, plan and run share parse_protocol.


def one_line_naming(capsys, path, field, *extra) -> str:
    """``validate`` exits 2 with one line that names the file and the field."""
    line = cli_error(capsys, "validate", path, *extra)
    assert str(path) in line and field in line, line
    return line


@pytest.mark.parametrize(
    "losses, message",
    [
        ("[{seeds: [0]}]", "needs a 'name'"),  # an entry's name deleted: was KeyError
        ("[{}]", "needs a 'name'"),
        ("[{curriculum: {easy: TL}}]", "curriculum spec needs 'hard'"),  # was KeyError
        ("[{curriculum: TL}]", "curriculum spec must be a mapping"),  # was AttributeError
        ("[{curriculum: {easy: TL, hard: {margin: 1}}}]", "needs a 'name'"),
        ("[{name: 5}]", "loss name must be a string"),
    ],
)
def test_a_loss_spec_of_the_wrong_shape_is_one_line(tmp_path, capsys, losses, message):
    path = write(tmp_path, GOOD + f"losses: {losses}\n")
    assert message in one_line_naming(capsys, path, "losses.0.coarse")


@pytest.mark.parametrize(
    "axis, message",
    [
        (
            "{name: albumentations, levels: [0, 1], params: {transform: 5}}",
            "transform must be a class name",  # was AttributeError
        ),
        (
            "{albumentations: {name: RandomFog, params: x}}",
            "params must be a mapping",  # was ValueError
        ),
        (
            "{albumentations: {name: RandomFog, params: {fog_coef_range: x}}}",
            "fog_coef_range: Input should be a valid tuple",  # was several lines of pydantic
        ),
    ],
)
def test_a_bad_albumentations_axis_is_one_line(tmp_path, capsys, axis, message):
    path = write(tmp_path, GOOD + f"sweep: {{perturbations: [{axis}]}}\n")
    assert message in one_line_naming(capsys, path, "sweep.perturbations.0")


def test_a_perturbation_constructor_that_raises_is_one_line(tmp_path, capsys, monkeypatch):
    from vprbench.perturb import GaussianNoise

    def broken(self, *args, **kwargs):
        raise TypeError("a plug-in's own bug")

    monkeypatch.setattr(GaussianNoise, "__init__", broken)
    path = write(tmp_path, GOOD + "sweep: {perturbations: [{name: gaussian_noise, levels: [0]}]}\n")
    line = one_line_naming(capsys, path, "sweep.perturbations.0")
    assert "TypeError: a plug-in's own bug" in line


@pytest.mark.parametrize(
    "sweep, field",
    [
        ("{seeds: []}", "sweep.seeds"),  # was IndexError in matrix.expand
        ("{zip: [[]]}", "sweep.zip.0"),  # was IndexError in matrix.expand
        ("{zip: [[seeds, seeds]]}", "sweep.zip"),
        ("{zip: [[describers], [describers]]}", "sweep.zip"),  # message lacked the file
        ("{seeds: [1, 2, 3], zip: [[describers, seeds]]}", "sweep.zip"),  # lacked the file
        ("{workers: 0}", "sweep.workers"),  # passed validate, failed the run
    ],
)
def test_an_empty_or_inconsistent_sweep_is_one_line(tmp_path, capsys, sweep, field):
    path = write(tmp_path, "name: t\ndescribers: [raw, hog]\n" + f"sweep: {sweep}\n")
    one_line_naming(capsys, path, field)


@pytest.mark.parametrize("bad", [-1, SEED_MAX + 1])
def test_a_losses_entry_seed_must_fit_the_rngs(tmp_path, capsys, bad):
    path = write(tmp_path, GOOD + f"losses: [{{name: TL, seeds: [{bad}]}}]\n")
    one_line_naming(capsys, path, "losses.0.seeds.0")


def test_empty_sequences_are_refused(tmp_path, capsys):
    one_line_naming(capsys, write(tmp_path, GOOD + "map: {sequences: []}\n"), "map.sequences")


@pytest.mark.parametrize(
    "profiles, field",
    [
        ("paper", "profiles"),  # was TypeError (a str "contains" the profile name)
        ("5", "profiles"),
        ("{paper: {'': 1}}", "profiles.paper"),  # message lacked the file
        ("{paper: {" + ".".join(["a"] * 40) + ": 1}}", "profiles.paper"),  # lacked the file
        ("{paper: {name.x: 1}}", "profiles.paper.name.x"),
    ],
)
def test_a_bad_profile_is_one_line_naming_the_file(tmp_path, capsys, profiles, field):
    path = write(tmp_path, GOOD + f"profiles: {profiles}\n")
    one_line_naming(capsys, path, field, "--profile", "paper")


def test_a_long_profile_name_is_not_echoed_in_full(tmp_path, capsys):
    path = write(tmp_path, GOOD + "profiles: {paper: {seed: 1}}\n")
    line = one_line_naming(capsys, path, "profiles", "--profile", "x" * 5000)
    assert "x" * 80 not in line


def test_profile_values_keep_their_type():
    from vprbench.protocol import apply_profile

    raw = load_yaml(GOOD + "profiles: {small: {losses: [{name: TL, margin: 1.0e-5}]}}\n", "<t>")
    losses = apply_profile(raw, "small", "<t>")["losses"]
    assert losses == [{"name": "TL", "margin": 1e-5}]  # not "1e-05", a string


@pytest.mark.parametrize(
    "text, field",
    [
        ('name: "a\\nb"\ndescribers: [raw]\n', "name"),  # was two lines
        (GOOD + 'queries: {conditions: ["a\\nb"]}\n', "queries.conditions"),
        ('name: t\ndescribers: ["a\\nb"]\n', "describers.0"),
    ],
)
def test_a_line_break_in_a_value_stays_on_one_line(tmp_path, capsys, text, field):
    assert "a\\nb" in one_line_naming(capsys, write(tmp_path, text), field)


def test_a_long_condition_is_not_echoed_in_full(tmp_path, capsys):
    path = write(tmp_path, GOOD + "queries: {conditions: [" + "x" * 5000 + "]}\n")
    line = one_line_naming(capsys, path, "queries.conditions")
    assert "x" * 80 not in line


def test_an_override_of_an_aliased_block_changes_only_that_block(tmp_path):
    text = GOOD + "training:\n  coarse: &stage {triplets: 100, freeze: 2}\n  fine: *stage\n"
    protocol = load_protocol(write(tmp_path, text), ["training.coarse.freeze=3"])
    assert (protocol.training.coarse.freeze, protocol.training.fine.freeze) == (3, 2)


@pytest.mark.parametrize("device", ["nosuch", "", "gpu0"])
def test_a_device_of_unknown_syntax_is_refused_before_the_run(tmp_path, capsys, device):
    path = write(tmp_path, GOOD + f"device: '{device}'\n")
    assert "unknown device" in one_line_naming(capsys, path, "device")


def test_a_device_this_machine_lacks_still_validates(tmp_path):
    # availability is checked by the run on its own machine (validate may run elsewhere)
    assert load_protocol(write(tmp_path, GOOD + "device: 'cuda:7'\n")).device == "cuda:7"


@pytest.mark.parametrize(
    "localization, field",
    [("{d: 1.0e+308}", "localization.d"), ("{k: 9223372036854775808}", "localization.k")],
)
def test_absurd_radius_and_k_are_one_line(tmp_path, capsys, localization, field):
    path = write(tmp_path, GOOD + f"localization: {localization}\n")
    assert "less than or equal" in one_line_naming(capsys, path, field)


@pytest.mark.slow
def test_a_radius_beyond_the_places_extent_is_a_warning_of_the_run(tmp_path):
    from vprbench.run import run_protocol
    from vprbench.validate import parse_protocol

    raw = {
        "name": "wide-d",
        "dataset": {
            "adapter": "synthetic",
            "environment": "synth-office-a",
            "params": {"height": 32, "width": 128, "map_spacing": 2.0, "query_spacing": 3.0},
        },
        "queries": {"conditions": ["cloudy"]},
        "describers": ["raw"],
        "localization": {"d": 900.0},
        "outputs": {"plots": False},
    }
    result = run_protocol(parse_protocol(raw), results_root=tmp_path, progress=False)
    (warning,) = [w for w in result.manifest["warnings"] if "localization.d" in w]
    assert "every prediction counts as correct" in warning
    assert (result.summary["recall_at_1"] == 100.0).all()


@pytest.mark.parametrize(
    "block, field",
    [
        ("training: {coarse: {triplets: 100000000000}}", "training.coarse.triplets"),
        ("training: {fine: {momentum: 1.0}}", "training.fine.momentum"),
        ("training: {fine: {r_neg: 1.0e+300}}", "training.fine.r_neg"),
        ("training: {coarse: {lr: 1.0e+30}}", "training.coarse.lr"),
        ("describe: {threads: 1000000000000000000000000000000}", "describe.threads"),
    ],
)
def test_absurd_training_and_execution_values_are_one_line(tmp_path, capsys, block, field):
    path = write(tmp_path, GOOD + f"{block}\n")
    one_line_naming(capsys, path, field)


def test_a_second_error_is_named_not_hidden(tmp_path, capsys):
    two = write(tmp_path, GOOD + "localization: {d: -1, k: 0}\n", "two.yaml")
    line = one_line_naming(capsys, two, "localization.d")
    assert "(and localization.k: Input should be greater than or equal to 1" in line
    three = write(tmp_path, GOOD + "localization: {d: -1, k: 0, h1: 5}\n", "three.yaml")
    line = one_line_naming(capsys, three, "localization.d")
    assert "(and 2 more at localization.h1, localization.k)" in line


def test_zipped_describers_and_losses_may_repeat_an_entry_but_not_a_pair(tmp_path, capsys):
    from vprbench.matrix import expand
    from vprbench.validate import load_protocol

    zipped = "sweep: {zip: [[describers, losses]]}\n"
    fine = write(tmp_path, "name: t\ndescribers: [raw, raw, hog]\nlosses: [none, TL, none]\n"
                 + zipped, "ok.yaml")  # fmt: skip
    cells = [c.cell_id for c in expand(load_protocol(fine)).cells]
    assert "raw | loss=none" in cells and "hog | loss=none" in cells
    twice = write(tmp_path, "name: t\ndescribers: [raw, raw]\nlosses: [none, none]\n" + zipped,
                  "twice.yaml")  # fmt: skip
    assert "duplicate entry 'raw with loss none'" in one_line_naming(capsys, twice, "losses")

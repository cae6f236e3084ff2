"""Every protocol error is one line naming the file, the key path and what was expected."""

import textwrap

import pytest
import yaml

from vprbench.errors import ProtocolError
from vprbench.protocol import apply_overrides
from vprbench.validate import load_protocol, parse_protocol

BASE = {
    "name": "t",
    "dataset": {"adapter": "synthetic", "environment": "synth-office-a"},
    "map": {"conditions": ["cloudy"]},
    "queries": {"conditions": ["cloudy", "night"]},
    "describers": ["raw", {"coarse": "fourier", "fine": "hog"}],
}


def write(tmp_path, data, name="p.yaml"):
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def with_(**changes):
    raw = yaml.safe_load(yaml.safe_dump(BASE))
    for dotted, value in changes.items():
        node = raw
        *parents, last = dotted.split("__")
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = value
    return raw


def test_valid_protocol_and_cells(tmp_path):
    p = load_protocol(write(tmp_path, BASE))
    assert [c.cell_id for c in p.describers] == ["raw", "fourier+hog"]
    assert p.localization.h1 == 0.5 and p.localization.h2 == 0.1
    assert p.localization.d is None  # the environment's radius: 0.5 m unless it says otherwise
    assert len(p.hash()) == 64


@pytest.mark.parametrize(
    "raw, expected",
    [
        (with_(seeed=1), "seeed: unknown key; did you mean 'seed'?"),
        (with_(localization__dd=1), "localization.dd: unknown key; did you mean 'd'?"),
        (with_(localization__d="far"), "localization.d: Input should be a valid number"),
        (with_(localization__d=-1), "localization.d: Input should be greater than 0"),
        (with_(localization__h1=1.5), "localization.h1: Input should be less than or equal to 1"),
        (
            with_(localization__h2=-0.1),
            "localization.h2: Input should be greater than or equal to 0",
        ),
        (
            with_(localization__mode="local"),
            "localization.mode: Input should be 'auto', 'hierarchical' or 'global'",
        ),
        (with_(queries={"conditions": []}), "queries.conditions: List should have at least 1 item"),
        (with_(describers=[]), "describers: List should have at least 1 item"),
        (
            with_(describers=["fourir"]),
            "describers.0.coarse.name: unknown describer 'fourir'; did you mean 'fourier'?",
        ),
        (
            with_(dataset__environment="synth-ofice-a"),
            "dataset.environment: unknown environment 'synth-ofice-a'; did you mean",
        ),
        (
            with_(dataset__adapter="synthetik"),
            "dataset.adapter: unknown dataset 'synthetik'; did you mean 'synthetic'?",
        ),
        (with_(dataset__params={"heigth": 64}), "dataset.params: heigth: unknown world parameter"),
        (
            with_(queries={"conditions": ["nigth"]}),
            "queries.conditions: environment 'synth-office-a' has no condition 'nigth'; "
            "did you mean 'night'?",
        ),
        (
            with_(
                dataset__environment="synth-courtyard",
                localization={"mode": "hierarchical"},
                map={"conditions": ["day"]},
                queries={"conditions": ["day"]},
            ),
            "localization.mode: hierarchical localization needs rooms",
        ),
        (with_(describers=["raw", "raw"]), "describers: duplicate entry 'raw'"),
        (with_(name="bad name/with slash"), "name: String should match pattern"),
    ],
)
def test_protocol_errors(tmp_path, raw, expected):
    path = write(tmp_path, raw)
    with pytest.raises(ProtocolError) as info:
        load_protocol(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert expected in message


def test_courtyard_needs_its_own_conditions(tmp_path):
    from vprbench.world import ENVIRONMENTS

    conds = list(ENVIRONMENTS.get("synth-courtyard").conditions)
    raw = with_(
        dataset__environment="synth-courtyard",
        map={"conditions": conds[:1]},
        queries={"conditions": conds},
        localization={"mode": "global", "d": 2.0},
    )
    assert load_protocol(write(tmp_path, raw)).localization.mode == "global"


def test_file_level_errors(tmp_path):
    with pytest.raises(ProtocolError, match="no such protocol file"):
        load_protocol(tmp_path / "missing.yaml")
    with pytest.raises(ProtocolError, match=r"not valid YAML \(line 2\)"):
        load_protocol(write(tmp_path, "name: x\n  bad: [\n"))
    with pytest.raises(ProtocolError, match="empty protocol file"):
        load_protocol(write(tmp_path, ""))
    with pytest.raises(ProtocolError, match="expected a YAML mapping"):
        parse_protocol(["a"], "src")


def test_overrides_apply_and_change_the_hash(tmp_path):
    path = write(tmp_path, BASE)
    plain = load_protocol(path)
    changed = load_protocol(path, ["localization.d=1.0", "describers.0=hog", "seed=3"])
    assert changed.localization.d == 1.0 and changed.seed == 3
    assert changed.describers[0].cell_id == "hog"
    assert changed.hash() != plain.hash()
    # outputs do not change results, so they do not change the hash
    assert load_protocol(path, ["outputs.dir=elsewhere"]).hash() == plain.hash()


@pytest.mark.parametrize(
    "override, message",
    [
        ("localization.d", "expected KEY.PATH=VALUE"),
        ("name.sub=1", "'name' is not a mapping"),
        ("localization.dd=1", "localization.dd: unknown key; did you mean 'd'?"),
        ("localization.d=[", "not valid YAML"),
    ],
)
def test_bad_overrides(tmp_path, override, message):
    with pytest.raises(ProtocolError, match=message):
        load_protocol(write(tmp_path, BASE), [override])


def test_apply_overrides_creates_nested_keys():
    raw = apply_overrides({}, ["dataset.params.height=32"], "x")
    assert raw == {"dataset": {"params": {"height": 32}}}


def test_shipped_protocols_validate():
    from pathlib import Path

    # (the real-dataset protocols need their data: tests/test_shipped_protocols.py)
    for path in sorted(Path(__file__).parent.parent.joinpath("protocols").glob("*.yaml")):
        if path.name not in ("cold_exp3.yaml", "360loc_exp3.yaml"):
            load_protocol(path)


def test_multiline_yaml_protocol(tmp_path):
    text = textwrap.dedent(
        """
        name: inline
        map: {conditions: [cloudy]}
        queries: {conditions: [sunny]}
        describers:
          - {name: raw, conf: {size: [8, 32]}}
        localization: {mode: global, d: 1.0}
        """
    )
    p = load_protocol(write(tmp_path, text))
    assert p.describers[0].coarse.conf == {"size": [8, 32]}
    assert p.describers[0].cell_id == "raw[size=[8, 32]]"

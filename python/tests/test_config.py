"""ceslam.Config: defaults, dotted keys with the CLI's checks and messages, TOML in and out."""

import pytest

import ceslam
from conftest import cli_error


def test_defaults_and_set_chain():
    c = ceslam.Config()
    assert c.get("planner.candidates") == ceslam.Config().get("planner.candidates")
    assert c.set("planner.candidates", 200).set("planner.cost", "tcm") is c
    assert c.get("planner.candidates") == 200
    assert c.get("planner.cost") == "tcm"
    c.set("planner.elite_fraction", 0.25)
    assert c.get("planner.elite_fraction") == 0.25
    c.set("planner.common_noise", False)
    assert c.get("planner.common_noise") is False


def test_to_dict_and_toml_round_trip(tmp):
    c = ceslam.Config().set("seed", 7).set("landmarks.count", 9)
    d = c.to_dict()
    assert d["seed"] == 7 and d["landmarks"]["count"] == 9
    assert isinstance(d["planner"], dict)
    path = tmp / "c.toml"
    path.write_text(c.to_toml())
    back = ceslam.Config.from_toml(path)
    assert back == c
    assert back.to_toml() == c.to_toml()
    assert ceslam.Config.from_toml_str(c.to_toml()) == c


@pytest.mark.parametrize(
    "key,value,text",
    [
        ("planner.candidates", -1, "-1"),
        ("planner.elite_fraction", 1.5, "1.5"),
        ("planner.cost", "tuv", "tuv"),
        ("planner.candidatez", 3, "3"),
        ("seed", "abc", "abc"),
    ],
)
def test_refused_value_names_key_value_rule_like_the_cli(ceslam_bin, key, value, text):
    c = ceslam.Config()
    before = c.to_toml()
    with pytest.raises(ceslam.ConfigError) as e:
        c.set(key, value)
    assert isinstance(e.value, ValueError)
    assert str(e.value) == cli_error(ceslam_bin, "run", "-q", "--set", f"{key}={text}")
    assert key.split("[")[0] in str(e.value)
    # Nothing lost: the configuration is unchanged.
    assert c.to_toml() == before


def test_value_of_unsupported_type_is_a_type_error():
    with pytest.raises(TypeError, match="bool, int, float, str"):
        ceslam.Config().set("seed", {"a": 1})


def test_file_errors(tmp, ceslam_bin):
    with pytest.raises(FileNotFoundError) as e:
        ceslam.Config.from_toml(tmp / "missing.toml")
    assert str(e.value) == cli_error(ceslam_bin, "run", "-q", "-c", str(tmp / "missing.toml"))
    bad = tmp / "bad.toml"
    bad.write_text("[planner]\ncandidatez = 3\n")
    with pytest.raises(ceslam.ConfigError) as e:
        ceslam.Config.from_toml(bad)
    assert "candidatez" in str(e.value)
    assert str(e.value) == cli_error(ceslam_bin, "run", "-q", "-c", str(bad))

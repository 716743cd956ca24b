"""rollflap_ros.files.yaml_doc: YAML read strictly, refused with line and column, never quoted; written back plain."""
from __future__ import annotations

import tracemalloc

import pytest
import yaml

from rollflap_ros.files import FileRefused
from rollflap_ros.files.yaml_doc import MAX_DEPTH, dump_yaml, load_yaml


def test_plain_yaml_reads_as_safe_load_does():
    text = "roll_deg: [10, -20.5]\nmodel: {c_star: 1.5, i_star: 0.1}\nname: ok\nflag: true\nnothing: null\n"
    assert load_yaml(text=text, source="p.yaml") == yaml.safe_load(text)
    assert load_yaml(text="", source="p.yaml") is None


# A billion-laughs document: each level refers nine times to the one before (9**9 leaves from 468 bytes).
BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{n}: &{n} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n"
    for p, n in zip("abcdefgh", "bcdefghi")) + "repeats: *i\n"


@pytest.mark.parametrize("text, message", [
    (BOMB, r"line 2, column \d+: an alias \(\*name\)"),
    ("model: &m {c_star: 1}\nother: *m\n", r"line 2, column 8: an alias"),
    ("base: &b {c_star: 1}\nmodel:\n  <<: *b\n", r"line 3, column 7: an alias"),
    ("model:\n  <<: {c_star: 1}\n", r"line 2, column 3: a merge key"),
    ("rest: 1\nrepeats: 2\nrest: 3\n", r"line 3, column 1: key 'rest' given twice \(first at line 1, column 1\)"),
    ("? [1, 2]\n: x\n", r"line 1, column 3: a key must be a plain value, got a list"),
    ("[" * 5000 + "]" * 5000, rf"line 1, column {MAX_DEPTH + 1}: nested more than {MAX_DEPTH} deep"),
    ("a: 1\n---\nb: 2\n", r"not valid YAML \(ComposerError at line 2, column 1"),
    ("x: !!python/object/apply:os.system ['touch pwned']\n", r"line 1, column 4: a tag \(!name\); this file takes none"),
    ("rest: !!float 1e5\n", r"line 1, column 7: a tag"),
    ("rest: 2001-13-45\n", r"line 1, column 7: a value that does not read as a timestamp \(ValueError\)"),
    ("roll_deg: [10]\x1b\n", r"not valid YAML \(a non-printable character at character 14\)"),
    ("x: [1, 2\ny: 3 'secret'\n", r"not valid YAML \(ParserError"),
])
def test_hostile_and_malformed_documents_are_refused_with_where(text, message):
    tracemalloc.start()
    try:
        with pytest.raises(FileRefused, match=message) as error:
            load_yaml(text=text, source="p.yaml")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(error.value).startswith("p.yaml")
    assert "secret" not in str(error.value) and "pwned" not in str(error.value) and len(str(error.value)) < 200
    assert peak < 20 * len(text) + (2 << 20), peak  # nothing built beyond the text's own size (a bomb: gigabytes)


def test_the_depth_bound_is_a_parameter_and_counts_every_level_down_to_the_value():
    assert load_yaml(text="a: {b: [c]}", source="s", max_depth=4) == {"a": {"b": ["c"]}}  # map, map, list, value
    with pytest.raises(FileRefused, match="nested more than 3 deep"):
        load_yaml(text="a: {b: [c]}", source="s", max_depth=3)


def test_what_dump_yaml_writes_reads_back_even_with_a_shared_value():
    shared = {"c_star": 1.5, "i_star": 0.1}
    data = {"runs": [{"run": 1, "model": shared}, {"run": 2, "model": shared}], "name": "ψ"}
    text = dump_yaml(data)
    assert "&" not in text and "*" not in text  # safe_dump would write an anchor and an alias here
    assert "&id001" in yaml.safe_dump(data)
    assert load_yaml(text=text, source="s") == data
    assert list(load_yaml(text=dump_yaml({"z": 1, "a": 2}), source="s")) == ["z", "a"]  # key order kept

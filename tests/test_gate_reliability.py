"""The gate with hostile names and a failed reference (issue 14): junit.xml is well-formed with
control characters in the suite name, labels and notes; nothing raw reaches the terminal; a
reference frame that fails its oracle check is a breach, never a pass."""

import json
import xml.etree.ElementTree as ET

from harness import engines as harness_engines
from harness.cli import main
from harness.safe_text import printable, xml_text

from harness_support import SPHERE, empty_frame
from test_gate import write_scene, write_suite

CONTROL = "".join(chr(c) for c in range(0x20) if c not in (0x09, 0x0A, 0x0D)) + "\x7f\x85"


def hostile_suite(tmp_path, thresholds="coverage_mismatch = 1.0"):
    write_scene(tmp_path / "sphere.toml", SPHERE)
    name = json.dumps("evil\x1b[2J\x00\x07" + "\u2028")
    label = json.dumps("lab\x1b]0;owned\x07el\x01\x0c")
    note = json.dumps("note\x08\x0b\x1f")
    p = tmp_path / "evil.toml"
    p.write_text(f"name = {name}\n[defaults]\nresolution = [16, 16]\n[thresholds]\n{thresholds}\n"
                 f"image_psnr = {{ min = 1000.0, note = {note} }}\n\n"
                 f"[[scenes]]\nscene = \"sphere.toml\"\nlabel = {label}\n")
    return p


def test_safe_text_escapes_every_control_character():
    s = printable(CONTROL, newlines=False)
    assert not any(ord(c) < 0x20 or 0x7F <= ord(c) <= 0x9F for c in s)
    x = xml_text(CONTROL + "\ufffe\ud800")
    ET.fromstring(f"<a b={json.dumps(x)}>{x.replace('&', '&amp;').replace('<', '&lt;')}</a>")
    assert "\\x1b" in s and "\\x00" in x


def test_gate_junit_is_well_formed_and_terminal_clean_with_control_characters(tmp_path, capsys):
    suite = hostile_suite(tmp_path)
    out = tmp_path / "g"
    rc = main(["gate", str(suite), "--out", str(out), "--no-cache", "-q", "--no-annotated"])
    assert rc == 1                                   # the image_psnr >= 1000 check breaches
    printed = capsys.readouterr()
    for stream in (printed.out, printed.err):
        assert not any(ord(c) < 0x20 and c not in "\n" or 0x7F <= ord(c) <= 0x9F for c in stream), repr(stream)
    assert "\\x1b" in printed.out
    root = ET.parse(out / "junit.xml").getroot()    # raises if not well-formed
    cases = root.iter("testcase")
    names = {c.get("classname") for c in cases}
    assert any("\\x1b" in n for n in names), names
    assert "\\x00" in root.find("testsuite").get("name")


def test_gate_breaches_when_the_reference_fails(tmp_path, capsys, monkeypatch):
    monkeypatch.setitem(harness_engines.RENDERERS, "reference", lambda scene, **kw: empty_frame(scene))
    suite = write_suite(tmp_path, {"coverage_mismatch": 1.0}, name="s",
                        scenes='[[scenes]]\nscene = "sphere.toml"\nresolution = [16, 16]\n')
    rc = main(["gate", str(suite), "--out", str(tmp_path / "g"), "--no-cache", "-q", "--no-annotated"])
    out = capsys.readouterr().out
    assert rc == 1 and "reference_valid" in out and "no hits" in out


def test_gate_refuses_a_suite_beyond_the_memory_limit_before_rendering(tmp_path, capsys):
    suite = tmp_path / "big.toml"
    suite.write_text('name = "big"\n[defaults]\nresolution = [16, 16]\nsubdivisions = 100000\n[thresholds]\n'
                     'coverage_mismatch = 1.0\n\n[[scenes]]\nscene = "default"\n')
    rc = main(["gate", str(suite), "--out", str(tmp_path / "g"), "--no-cache", "-q", "--memory-limit", "8G"])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and "reference mesh" in err and "--memory-limit" in err
    assert not (tmp_path / "g").exists()

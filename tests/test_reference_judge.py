"""The reference is a judge that may not abstain: the CI gate's ``reference_uncertain``
threshold fails a run whose reference leaves more pixels unproven than it allows."""

from pathlib import Path

import numpy as np

from harness import engines as harness_engines
from harness.cli import main
from harness.gate import load_suite

CI_SUITE = Path(__file__).resolve().parents[1] / "harness" / "suites" / "ci.toml"
LABEL = "plane-shadows"


def _gate(tmp_path, *extra):
    out = tmp_path / "gate-report"
    rc = main(["gate", str(CI_SUITE), "--out", str(out), "--no-cache", "-q", "--no-annotated",
               "--only", LABEL, *extra])
    return rc


def test_a_gate_whose_reference_abstains_beyond_the_threshold_breaches(tmp_path, capsys, monkeypatch):
    suite = load_suite(str(CI_SUITE))
    case = next(s for s in suite.scenes if s.label == LABEL)
    limit = case.thresholds["reference_uncertain"].value
    honest = harness_engines.RENDERERS["reference"]
    shares = []

    def abstaining(scene, **kw):
        """The certified reference, but it abstains on just over the allowed share of the hit
        pixels (their hits kept, as an unproven reference keeps its facet hits)."""
        frame = honest(scene, **kw)
        rows = np.flatnonzero(frame.hit.ravel() & ~frame.uncertain.ravel())
        n_union = int(frame.hit.sum())
        want = int(np.floor(limit * n_union)) + 2 - int(frame.uncertain.sum())
        unsure = frame.uncertain.copy().ravel()
        unsure[rows[np.linspace(0, rows.size - 1, max(want, 0)).astype(np.int64)]] = True
        frame.uncertain = unsure.reshape(frame.hit.shape)
        shares.append(int(frame.uncertain.sum()) / n_union)
        return frame

    monkeypatch.setitem(harness_engines.RENDERERS, "reference", abstaining)
    rc = _gate(tmp_path)
    printed = capsys.readouterr().out
    assert shares and shares[0] > limit
    assert rc == 1, printed
    breaches = [ln for ln in printed.splitlines() if ln.startswith("BREACH")]
    assert any(ln.split()[1:3] == [LABEL, "reference_uncertain"] for ln in breaches), printed

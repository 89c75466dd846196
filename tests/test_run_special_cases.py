"""`idm-harness run --special-cases` adds the per-case page (paper vs minmax vs reference and oracle)."""

import re

from harness.cli import main


def test_run_special_cases_page_has_both_methods(tmp_path):
    out = tmp_path / "report"
    rc = main(["run", "fig6-spikes", "--resolution", "24x24", "--special-cases", "--no-bump", "-q",
               "--out", str(out)])
    assert rc == 0
    page = (out / "special-cases.html").read_text()
    assert "paper" in page and "minmax" in page
    # one row per case with a ray count, the 'all rays' row covering every pixel
    m = re.search(r"all rays</td><td[^>]*>(\d+)<", page)
    assert m and int(m.group(1)) == 24 * 24
    assert 'href="special-cases.html"' in (out / "index.html").read_text()

"""JUnit XML for CI systems: one testsuite per gate run, one testcase per (scene, metric)."""

from __future__ import annotations

from xml.sax.saxutils import escape as xml_escape
from xml.sax.saxutils import quoteattr

from .judge import fmt_number


def junit_xml(suite, results, wall):
    """The JUnit XML text of a gate run (``results``: SceneResults with their ``checks``)."""
    cases, n, failures = [], 0, 0
    for r in results:
        t = sum(r.wall.values())
        per = t / max(len(r.checks), 1)
        for c in r.checks:
            n += 1
            op = "<=" if c.direction == "max" else ">="
            case = (f"<testcase classname={quoteattr(f'{suite.name}.{r.label}')} name={quoteattr(c.metric)} "
                    f'time="{per:.3f}">')
            if not c.ok:
                failures += 1
                msg = f"{c.metric} = {fmt_number(c.value)}, expected {op} {fmt_number(c.threshold)}"
                case += f"<failure message={quoteattr(msg)} type=\"threshold\">{xml_escape(c.line())}</failure>"
            else:
                text = f"{c.metric} = {fmt_number(c.value)} {op} {fmt_number(c.threshold)}"
                case += f"<system-out>{xml_escape(text)}</system-out>"
            cases.append(case + "</testcase>")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f"<testsuites><testsuite name={quoteattr('idm-harness gate ' + suite.name)} tests=\"{n}\" "
            f'failures="{failures}" errors="0" time="{wall:.3f}">\n' + "\n".join(cases)
            + "\n</testsuite></testsuites>\n")


__all__ = ["junit_xml"]

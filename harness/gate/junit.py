"""JUnit XML for CI systems: one testsuite per gate run, one testcase per (scene, metric)."""

from __future__ import annotations

from xml.sax.saxutils import escape as xml_escape
from xml.sax.saxutils import quoteattr

from ..safe_text import xml_text
from .judge import fmt_number


def _attr(text):
    return quoteattr(xml_text(text))


def _text(text):
    return xml_escape(xml_text(text))


def junit_xml(suite, results, wall):
    """The JUnit XML text of a gate run (``results``: SceneResults with their ``checks``)."""
    cases, n, failures = [], 0, 0
    for r in results:
        t = sum(r.wall.values())
        per = t / max(len(r.checks), 1)
        for c in r.checks:
            n += 1
            op = "<=" if c.direction == "max" else ">="
            case = (f"<testcase classname={_attr(f'{suite.name}.{r.label}')} name={_attr(c.metric)} "
                    f'time="{per:.3f}">')
            if not c.ok:
                failures += 1
                msg = f"{c.metric} = {fmt_number(c.value)}, expected {op} {fmt_number(c.threshold)}"
                case += f"<failure message={_attr(msg)} type=\"threshold\">{_text(c.line())}</failure>"
            else:
                text = f"{c.metric} = {fmt_number(c.value)} {op} {fmt_number(c.threshold)}"
                case += f"<system-out>{_text(text)}</system-out>"
            cases.append(case + "</testcase>")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            f"<testsuites><testsuite name={_attr('idm-harness gate ' + suite.name)} tests=\"{n}\" "
            f'failures="{failures}" errors="0" time="{wall:.3f}">\n' + "\n".join(cases)
            + "\n</testsuite></testsuites>\n")


__all__ = ["junit_xml"]

"""Judging a gate: each (scene, metric) measured value against its threshold."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..compare import jsonable


def fmt_number(v):
    """A measured value for a message ("nan" when it could not be computed)."""
    if v is None:
        return "nan"
    return f"{float(v):.6g}"


def json_number(v):
    """A float for JSON (``harness.compare.jsonable``: NaN as None, "inf"/"-inf" strings)."""
    return None if v is None else jsonable(float(v))


@dataclass
class Check:
    """One (scene, metric) judgement."""

    scene: str
    metric: str
    value: float
    threshold: float
    direction: str
    note: str = ""

    @property
    def ok(self):
        v = self.value
        if v is None or (isinstance(v, float) and math.isnan(v)):
            return False                       # a metric that could not be computed fails
        return v <= self.threshold if self.direction == "max" else v >= self.threshold

    def line(self):
        op = ">" if self.direction == "max" else "<"
        return (f"BREACH {self.scene} {self.metric} = {fmt_number(self.value)} {op} threshold "
                f"{fmt_number(self.threshold)}" + (f" ({self.note})" if self.note else ""))

    def to_dict(self):
        return {"scene": self.scene, "metric": self.metric, "value": json_number(self.value),
                "threshold": self.threshold, "direction": self.direction, "ok": self.ok, "note": self.note}


def judge(label, metrics, thresholds):
    """[Check] of one scene's metrics against its thresholds ({metric: Threshold})."""
    return [Check(label, t.metric, metrics.get(t.metric, math.nan), t.value, t.direction, t.note)
            for t in thresholds.values()]


__all__ = ["Check", "fmt_number", "json_number", "judge"]

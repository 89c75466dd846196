"""The roles the harness gives engines, by name only (importing this imports no engine).

* ``idm`` — the engine under test (one of the IDM search methods by default, ``minmax``);
* ``reference`` — the truth: the certified reference mesh;
* ``bump`` — the baseline: Blinn bump mapping on the undisplaced surfaces;
* ``oracle`` — the brute-force march that checks the reference.
"""

REFERENCE = "reference_mesh"
BASELINE = "bump"
ORACLE = "brute_force"
DEFAULT_ENGINE = "minmax"

ROLE_ENGINES = {"idm": DEFAULT_ENGINE, "reference": REFERENCE, "bump": BASELINE, "oracle": ORACLE}
"""role -> the registry name of the engine that plays it unless another is named."""

ROLE_TITLES = {"idm": "IDM (inverse displacement mapping)", "reference": "Reference (Embree mesh)",
               "bump": "Bump mapping (baseline)", "oracle": "Brute-force oracle"}

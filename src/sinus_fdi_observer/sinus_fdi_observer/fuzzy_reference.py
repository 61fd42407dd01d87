"""The reference engine's setup: a `MamdaniSystem` built again with scikit-fuzzy.

skfuzzy.control with the same gaussmf sets (centres, sigmas), the same rules, centroid
defuzzification on the same output universe. Each antecedent is sampled at
ANTECEDENT_SAMPLES points over its sets' range; skfuzzy fuzzifies by linear
interpolation between those samples, so inputs on them are fuzzified exactly. The
Mamdani engine is checked against it (test/test_fuzzy.py) and timed against it
(`sinus_bringup.bench.perf`). scikit-fuzzy is a test and benchmark dependency only:
it is imported inside `skfuzzy_system`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sinus_fdi_observer.fuzzy import MamdaniSystem

ANTECEDENT_SAMPLES = 401


def skfuzzy_system(system: MamdaniSystem) -> tuple[Any, np.ndarray, np.ndarray]:
    """(the skfuzzy ControlSystem of `system`, the e universe, the de universe)."""
    import skfuzzy
    from skfuzzy import control as ctrl

    e_universe = np.linspace(system.error_sets.low, system.error_sets.high, ANTECEDENT_SAMPLES)
    de_universe = np.linspace(system.change_sets.low, system.change_sets.high, ANTECEDENT_SAMPLES)
    e = ctrl.Antecedent(e_universe, "e")
    de = ctrl.Antecedent(de_universe, "de")
    out = ctrl.Consequent(np.array(system.output_universe), "out", defuzzify_method="centroid")
    for var, sets in ((e, system.error_sets), (de, system.change_sets), (out, system.output_sets)):
        for label, c, s in zip(sets.labels, sets.centers, sets.sigmas, strict=True):
            var[label] = skfuzzy.gaussmf(var.universe, c, s)
    rules = [
        ctrl.Rule(e[le] & de[lde], out[system.rules[i][j]])
        for i, le in enumerate(system.error_sets.labels)
        for j, lde in enumerate(system.change_sets.labels)
    ]
    return ctrl.ControlSystem(rules), e_universe, de_universe

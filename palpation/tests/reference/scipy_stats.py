#!/usr/bin/env python3
"""Reference values for palpation::stats, computed by SciPy.

    python3 palpation/tests/reference/scipy_stats.py > palpation/tests/reference/scipy_stats.json

The data sets are fixed here (no randomness): small groups in the range of the thesis's
Table 5.5 (testis stiffness index, N/m) and Table 5.10 (seminiferous tubule), a paired set,
a three-group ANOVA, and a widely separated pair whose p-value is far in the tail. The test
`palpation/tests/scipy_reference.rs` reads the JSON and requires agreement to 1e-6.
"""
import json
import sys

import numpy
import scipy
from scipy import stats

testis_control = [1.46, 1.12, 1.83, 1.71, 1.05, 1.52, 1.95, 1.27]
testis_crypt = [0.40, 0.28, 0.55, 0.33, 0.61, 0.37]
tubule_control = [0.11, 0.06, 0.17, 0.09, 0.14, 0.05, 0.16, 0.10, 0.12]
tubule_crypt = [0.07, 0.04, 0.10, 0.05, 0.09, 0.06, 0.11]
before = [1.21, 1.35, 0.98, 1.44, 1.10, 1.29]
after = [1.02, 1.30, 0.91, 1.21, 1.08, 1.15]
far_a = [10.1, 10.3, 9.9, 10.2, 10.0, 10.4, 9.8, 10.1, 10.2, 10.0]
far_b = [1.1, 0.9, 1.0, 1.2, 0.8, 1.0, 1.1, 0.9]
anova = {"a": [1.46, 1.12, 1.83, 1.71], "b": [0.40, 0.28, 0.55, 0.33, 0.61], "c": [0.90, 1.10, 0.75]}


def two(name, a, b):
    welch = stats.ttest_ind(a, b, equal_var=False)
    student = stats.ttest_ind(a, b, equal_var=True)
    return [
        {"name": name, "test": "welch", "groups": {"a": a, "b": b},
         "statistic": float(welch.statistic), "df": float(welch.df), "p_value": float(welch.pvalue)},
        {"name": name, "test": "student", "groups": {"a": a, "b": b},
         "statistic": float(student.statistic), "df": float(student.df), "p_value": float(student.pvalue)},
    ]


cases = []
cases += two("testis", testis_control, testis_crypt)
cases += two("tubule", tubule_control, tubule_crypt)
cases += two("far", far_a, far_b)
paired = stats.ttest_rel(before, after)
cases.append({"name": "paired", "test": "paired", "groups": {"a": before, "b": after},
              "statistic": float(paired.statistic), "df": float(paired.df), "p_value": float(paired.pvalue)})
f = stats.f_oneway(*anova.values())
cases.append({"name": "anova", "test": "anova", "groups": anova,
              "statistic": float(f.statistic), "df": [len(anova) - 1, sum(map(len, anova.values())) - len(anova)],
              "p_value": float(f.pvalue)})
json.dump({"scipy": scipy.__version__, "numpy": numpy.__version__, "cases": cases}, sys.stdout, indent=1)
print()

"""The same fuzzy system in scikit-fuzzy, for the agreement tests and the speed benchmark.

scikit-fuzzy is a test/benchmark extra (``pip install -e .[test]``), never a run-time
dependency; its 0.5.0 wheel declares no dependencies, so the extra also names networkx.
Every input breakpoint is put on scikit-fuzzy's input universe (it interpolates
membership functions linearly between universe points), and the output universe is
the FIS's own sample grid, so both compute the same aggregate.
"""

import numpy as np


def to_skfuzzy(fis, extra_points: int = 0):
    import skfuzzy as fuzz
    from skfuzzy import control as ctrl

    def universe(var, n, exact):
        lo, hi = var.range
        u = np.linspace(lo, hi, n)
        if exact:   # put every breakpoint on the universe so interpolation is exact
            bps = [p for _, mf in var.terms for p in mf.breakpoints if lo <= p <= hi]
            u = np.union1d(u, bps)
        return u

    def mf_values(mf, u):
        if mf.kind == "trimf":
            return fuzz.trimf(u, list(mf.params))
        if mf.kind == "trapmf":
            return fuzz.trapmf(u, list(mf.params))
        return fuzz.gaussmf(u, mf.params[1], mf.params[0])

    ants, cons = [], []
    for v in fis.inputs:
        a = ctrl.Antecedent(universe(v, 2001 + extra_points, True), v.name)
        for tn, mf in v.terms:
            a[tn] = mf_values(mf, a.universe)
        ants.append(a)
    for v in fis.outputs:
        c = ctrl.Consequent(universe(v, fis.num_points, False), v.name, defuzzify_method="centroid")
        for tn, mf in v.terms:
            c[tn] = mf_values(mf, c.universe)
        cons.append(c)
    rules = []
    for r in fis.rules:
        terms = [ants[j][fis.inputs[j].terms[abs(k) - 1][0]] if k > 0 else ~ants[j][fis.inputs[j].terms[abs(k) - 1][0]]
                 for j, k in enumerate(r.antecedent) if k != 0]
        ante = terms[0]
        for t in terms[1:]:
            ante = (ante & t) if r.connection == 1 else (ante | t)
        conseq = [cons[o][fis.outputs[o].terms[k - 1][0]] for o, k in enumerate(r.consequent) if k > 0]
        rules.append(ctrl.Rule(ante, conseq))
    system = ctrl.ControlSystem(rules)
    return ctrl.ControlSystemSimulation(system), [v.name for v in fis.inputs], [v.name for v in fis.outputs]


def skfuzzy_eval(sim, in_names, out_names, x):
    for n, v in zip(in_names, x):
        sim.input[n] = float(v)
    sim.compute()
    return np.array([sim.output[n] for n in out_names])

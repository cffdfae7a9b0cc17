"""The TrajectoryAdapter's cost per integrator evaluation while active: EvalTimeDerivatives plus the
desired_task_state output at a new continuous state each time (as an integrator stage asks them), with the
approach speed bound on. Prints the median over 7 repeats of 2000 evaluations (us) and a fingerprint of the
values (equal fingerprints: the same numbers).

    .venv/bin/python benchmarks/bench_adapter.py
"""
import statistics
import time
from types import SimpleNamespace

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantValueSource, ConstantVectorSource

from drake_afc.math.force_loop import ForceLoopConfig
from drake_afc.systems.trajectory_adapter import TrajectoryAdapter

rng = np.random.default_rng(4)
J_bar, Z = rng.normal(size=(7, 6)), rng.normal(size=7)
L = np.array([1.48, 1.48, 1.75, 1.31, 2.27, 2.36, 2.36])
b = DiagramBuilder()
a = b.AddSystem(TrajectoryAdapter(ForceLoopConfig(desired_force=20.0, initial_stiffness=100.0), [0, 0, -1.0], np.zeros(3), 0.0,
                                  velocity_limits=L, held_joint=1, min_abs_z=0.1))
nom = np.zeros(19); nom[3] = 1.0
for src, port in zip([ConstantVectorSource(nom), ConstantVectorSource([100.0]), ConstantVectorSource(np.r_[0, 0, -3.0, 0, 0, 0])],
                     ["nominal_task_state", "stiffness_estimate", "contact_wrench"]):
    b.Connect(b.AddSystem(src).get_output_port(), a.GetInputPort(port))
b.Connect(b.AddSystem(ConstantValueSource(AbstractValue.Make(SimpleNamespace(J_bar=J_bar, Z=Z)))).get_output_port(), a.GetInputPort("kinematics"))
d = b.Build(); root = d.CreateDefaultContext(); c = a.GetMyContextFromRoot(root)
c.get_mutable_discrete_state(0).SetFromVector([1.0, 0.0, 0.0]); root.SetTime(0.05)
out = []
times = []
for rep in range(7):
    t0 = time.perf_counter()
    for k in range(2000):
        c.SetContinuousState([-0.01 * k / 2000, 0.01, 1e-5, 0.0])
        der = a.EvalTimeDerivatives(c).CopyToVector()
        y = a.GetOutputPort("desired_task_state").Eval(c)
        if rep == 0 and k % 500 == 0:
            out.append(np.r_[der, y])
    times.append((time.perf_counter() - t0) / 2000 * 1e6)
print("median us per (derivatives + output):", round(statistics.median(times), 1))
print("fingerprint:", repr(float(np.sum(np.abs(np.array(out)) * np.arange(1, np.array(out).size + 1).reshape(np.array(out).shape)))))

"""The other yardstick: what an FMPy user writes by hand to close the paper's loop around our FMU.

The same FMU through FMPy's `FMU2Slave` (`setReal / doStep / getReal` every millisecond), the
controller on NumPy arrays written the obvious way (as in cosim/apps/numpy_baseline.py), the
nominal scenario with PID + FNN. Run by `spherebot bench` as its own process.
Usage: python -m cosim.apps.fmpy_loop FMU [--out FILE.csv]
"""

import shutil
import sys
import time

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

START = time.perf_counter()
h, T = 0.001, 15.0
k_p, k_d, a_pi, b_pi, alpha, delta = 1.0, 0.05, 1.0, 2.0, 100.0, 0.05

fmu_path = sys.argv[1]
md = read_model_description(fmu_path)
vr = {v.name: v.valueReference for v in md.modelVariables}
unzipdir = extract(fmu_path)
fmu = FMU2Slave(guid=md.guid, unzipDirectory=unzipdir, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="plant")
fmu.instantiate()
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
fmu.exitInitializationMode()

c_a, s_a = np.array([-1.0, 0.0, 1.0]), np.ones(3)
c_b, s_b = np.array([-2.0, 0.0, 2.0]), np.full(3, 2.0)
F = np.zeros((3, 3))
e_prev = ed_prev = None
integral = 0.0
rows = []
LOOP = time.perf_counter()
n = int(round(T / h))
for k in range(n + 1):
    t = k * h
    ref = 1.0 if t < 5.0 else (2.0 if t < 10.0 else 1.5)
    omega = fmu.getReal([vr["omega"]])[0]
    e = ref - omega
    ed = 0.0 if e_prev is None else (e - e_prev) / h
    edd = 0.0 if ed_prev is None else (ed - ed_prev) / h
    e_prev, ed_prev = e, ed
    exponents = (((e - c_a) / s_a) ** 2)[:, None] + (((ed - c_b) / s_b) ** 2)[None, :]
    W = np.exp(-(exponents - exponents.min()))
    W = W / np.sum(W)
    tau_n = np.sum(W * F)
    u = k_p * e + k_d * ed
    integral += u * h
    tau_c = a_pi * u + b_pi * integral
    tau = tau_c - tau_n
    rows.append((t, ref, omega, tau, tau_c, tau_n))
    sgn = tau_c / (abs(tau_c) + delta)
    sA, sB = e - c_a, ed - c_b
    F = F - h * W / np.sum(W * W) * alpha * sgn
    c_a = c_a + h * (ed + sA * alpha * sgn)
    s_a = np.clip(s_a - h * (s_a + s_a**3 / max(sA @ sA, 1e-6)) * alpha * sgn, 1e-3, 1e6)
    c_b = c_b + h * (edd + sB * alpha * sgn)
    s_b = np.clip(s_b - h * (s_b + s_b**3 / max(sB @ sB, 1e-6)) * alpha * sgn, 1e-3, 1e6)
    if k == n:
        break
    fmu.setReal([vr["tau"]], [tau])
    fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
loop_time = time.perf_counter() - LOOP
fmu.terminate()
fmu.freeInstance()
shutil.rmtree(unzipdir, ignore_errors=True)
if "--out" in sys.argv:
    np.savetxt(sys.argv[sys.argv.index("--out") + 1], np.array(rows), delimiter=",",
               header="time,reference,omega,tau,tau_c,tau_n", comments="")
print(f"fmpy loop: {len(rows)} steps, {loop_time:.3f} s in the loop, {time.perf_counter() - START:.3f} s in all")

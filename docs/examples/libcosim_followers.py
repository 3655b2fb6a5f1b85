"""Four native follower FMUs in libcosim (libcosimpy), connected to each other, without noisesel.

Run it in any Python that has libcosimpy (``pip install libcosimpy``), from a folder holding
``noisesel_follower1.fmu`` .. ``noisesel_follower4.fmu`` of ``configs/paper.toml``::

    for a in 1 2 3 4; do noisesel export-fmu configs/paper.toml --agent $a --out fmus/; done
    cd fmus && python ../docs/examples/libcosim_followers.py

Each follower's ``message.*`` outputs feed the ``neighbor<j>.*`` inputs of the others.  There is
no plant in this example (that is a system of plant and leader FMUs): the measurements and the
leader's reference are held at fixed values, so the torques settle to the effort that holds the
arms there.  libcosim reads outputs after ``doStep``, so messages arrive one step late
(docs/fmu.md, "How the master orders the exchange").
"""

import math
import sys
import time

from libcosimpy.CosimEnums import CosimExecutionState
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

AGENTS, JOINTS, SIGNALS = (1, 2, 3, 4), (1, 2, 3), ("q", "qd", "qdd_hat", "noise_level")

log_output_level(CosimLogLevel.WARNING)
ex = CosimExecution.from_step_size(step_size=1e6)  # the sensor period, 1 ms, in ns
idx = {a: ex.add_local_slave(CosimLocalSlave(fmu_path=f"noisesel_follower{a}.fmu", instance_name=f"follower{a}"))
       for a in AGENTS}
vr = {a: {v.name.decode(): v.reference for v in ex.slave_variables(idx[a])} for a in AGENTS}
for i in AGENTS:
    for j in AGENTS:
        for sig in SIGNALS:
            for k in JOINTS:
                name = f"neighbor{j}.{sig}[{k}]"
                if name in vr[i]:  # j is a neighbour of i in some phase of the topology
                    ex.connect_real_variables(idx[j], vr[j][f"message.{sig}[{k}]"], idx[i], vr[i][name])
for a in AGENTS:
    for k, value in zip(JOINTS, (0.1, 0.9, -1.5)):
        ex.real_initial_value(idx[a], vr[a][f"y[{k}]"], value)
        ex.real_initial_value(idx[a], vr[a][f"leader.q[{k}]"], value)
observer = CosimObserver.create_last_value()
ex.add_observer(observer)
t0 = time.perf_counter()
ok = ex.simulate_until(target_time=1e9)  # 1 s
wall = time.perf_counter() - t0
if not ok or ex.status().state != CosimExecutionState.STOPPED.value:
    sys.exit(f"libcosim stopped with an error: {ex.status()}")
print(f"1 s of {len(AGENTS)} follower FMUs in {wall:.2f} s (RTF {1.0 / wall:.2f})")
for a in AGENTS:
    tau = observer.last_real_values(idx[a], [vr[a][f"tau[{k}]"] for k in JOINTS])
    assert all(math.isfinite(x) for x in tau), tau
    print(f"follower {a}: tau = " + ", ".join(f"{x:+.4f}" for x in tau) + " N m")

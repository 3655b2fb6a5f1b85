"""Run a noisesel SSP system in libcosim (libcosimpy), without noisesel, and write the plants' q to CSV.

Run it in any Python that has libcosimpy (``pip install libcosimpy``; nothing else)::

    noisesel export-ssp configs/paper.toml --out paper.ssp
    python docs/examples/libcosim_system.py paper.ssp q.csv

libcosim reads the system, its connections and its step from the archive; every FMU inside is
native code.  The CSV has one row per communication point: t, then plant<i>.q[k] for every robot
and joint.  These are the q of ``noisesel run`` with ``simulation.exchange = "jacobi"`` (docs/fmu.md,
"Systems").

Exit codes: 0, 1 when libcosim stops with an error, 2 for an archive this script refuses to hand to
libcosim (an entry that would unpack outside its folder).  This script checks the entries only: a
crafted ParameterBinding that an FMU refuses makes libcosim abort the process.  ``noisesel cosim
FILE.ssp`` checks every binding against the FMUs' own rules first.
"""

import csv
import sys
import time
import xml.etree.ElementTree as ET
import zipfile

from libcosimpy.CosimEnums import CosimExecutionState, CosimVariableType
from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
from libcosimpy.CosimObserver import CosimObserver

SSD = "{http://ssp-standard.org/SSP1/SystemStructureDescription}"
OSP = "{http://opensimulationplatform.com/SSP/OSPAnnotations}"


def refuse_unsafe_entries(z: zipfile.ZipFile, label: str) -> None:
    """libcosim unpacks every entry where its path says, so check them first (as noisesel cosim does):
    no absolute path, drive letter or backslash, no '..', no symbolic link; the FMUs inside as well."""
    import io
    import stat

    for info in z.infolist():
        name = info.filename
        if ("\\" in name or name.startswith("/") or name[1:2] == ":" or ".." in name.split("/")
                or stat.S_ISLNK(info.external_attr >> 16)):
            print(f"{label}: refusing to unpack the entry {name!r}", file=sys.stderr)
            sys.exit(2)
        if name.lower().endswith(".fmu"):
            with zipfile.ZipFile(io.BytesIO(z.read(info))) as inner:
                refuse_unsafe_entries(inner, f"{label}: {name}")


ssp, csv_path = sys.argv[1], (sys.argv[2] if len(sys.argv) > 2 else "q.csv")
with zipfile.ZipFile(ssp) as z:
    refuse_unsafe_entries(z, ssp)
    root = ET.fromstring(z.read("SystemStructure.ssd"))
stop = float(root.find(f"{SSD}DefaultExperiment").get("stopTime"))
step = float(root.find(f".//{OSP}FixedStepAlgorithm").get("baseStepSize"))
points = round(stop / step) + 1

log_output_level(CosimLogLevel.ERROR)
ex = CosimExecution.from_ssp_file(ssp)
slaves = {info.name.decode(): info.index for info in ex.slave_infos()}
watched = []  # (column, slave, value reference)
for name in sorted(s for s in slaves if s.startswith("plant")):
    for v in ex.slave_variables(slaves[name]):
        if v.name.decode().startswith("q["):
            watched.append((f"{name}.{v.name.decode()}", slaves[name], v.reference))
observer = CosimObserver.create_time_series(buffer_size=points + 2)
ex.add_observer(observer)
for _, idx, vr in watched:
    observer.start_time_series(idx, vr, CosimVariableType.REAL)
t0 = time.perf_counter()
# one step past the stop time: libcosimpy 0.0.6 leaves the last recorded sample out of what it returns
ok = ex.simulate_until(target_time=round((stop + step) * 1e9))
wall = time.perf_counter() - t0
if not ok or ex.status().state != CosimExecutionState.STOPPED.value:
    sys.exit(f"libcosim stopped with an error: {ex.status()}")
columns = []
for _, idx, vr in watched:
    _t, steps, values = observer.time_series_real_samples(idx, vr, from_step=0, sample_count=points + 1)
    by_step = dict(zip(steps, values))
    columns.append([by_step[k] for k in range(points)])
with open(csv_path, "w", newline="") as fh:
    out = csv.writer(fh)
    out.writerow(["t"] + [c for c, _, _ in watched])
    for k in range(points):
        out.writerow([repr(k * step)] + [repr(col[k]) for col in columns])
print(f"{stop:g} s of {len(slaves)} FMUs in {wall:.2f} s (RTF {stop / wall:.2f}); wrote {csv_path}")

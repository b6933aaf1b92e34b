# %% [markdown]
# # A small Scenario 2 figure from `lanechange fidelity --points quick`
#
# `lanechange fidelity --points quick` runs the six planners of the paper at ρ = 1 (Scenario 2) for λ in {1, 4}
# on the job queue, stores every episode in a SQLite file and compares each cell with the paper's numbers.  Here
# it runs at a tiny size (a few episodes, a small search), then the stored cells are drawn as the paper's
# Pareto figure: success against hard brakes per km, one curve per planner through its λ values, the paper's
# curves faint and dashed.  At this size the points are noise; `--episodes 300 --iterations 1000` (the defaults)
# gives the real figure, in about an hour on two cores.

# %%
import io
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from IPython.display import Image, display

from lanechange.jobs.aggregate import aggregate_job
from lanechange.jobs.plots import pareto_figure
from lanechange.jobs.store import Store

TINY = os.environ.get("EXAMPLE_SIZE") == "tiny"
EPISODES, ITERATIONS, DEPTH = (2, 10, 4) if TINY else (30, 300, 40)
db = Path(tempfile.mkdtemp(prefix="fidelity-")) / "quick.sqlite"

# %%
cli = [sys.executable, "-m", "lanechange.cli.main"]
argv = ["fidelity", "--points", "quick", "--episodes", str(EPISODES), "--iterations", str(ITERATIONS)]
argv += ["--depth", str(DEPTH), "--workers", "1", "--db", str(db), "--json", "--quiet"]
done = subprocess.run(cli + argv, capture_output=True, text=True, check=False)
result = json.loads(done.stdout.strip().splitlines()[-1])  # exit 1 means some points fail: expected this small
print(f"{result['n_points']} points, {result['n_failed']} outside the paper's band at {EPISODES} episodes each")

# %% [markdown]
# Every job's cells from the store (jobs.aggregate: success, unsafe and hard-brake rates with standard errors).

# %%
with Store(db) as store:
    cells = [cell for job_id in result["jobs"] for cell in aggregate_job(store, job_id)]
for cell in cells[:4]:
    print(cell.planner, cell.lam, f"success {cell.success_fraction:.2f}", f"brakes/km {cell.hard_brakes_per_km:.2f}")
assert {c.rho_sim for c in cells} == {1.0} and len({c.planner for c in cells}) == 6

# %% [markdown]
# The figure is the report's (`lanechange report` writes the same one as `pareto_brakes_rho1.png`).

# %%
figure = pareto_figure(cells, rho=1.0, metric="brakes")
png = io.BytesIO()
figure.savefig(png, format="png", dpi=100)
display(Image(png.getvalue()))

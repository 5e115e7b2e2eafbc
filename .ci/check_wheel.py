"""The installed wheel, used as a new user would: run from an empty folder, no checkout on sys.path.

Called by .ci/run with the python of a fresh venv that holds only the wheel and its
dependencies. Exits non-zero with a message on the first failed check.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

here = Path.cwd()
bin_dir = Path(sys.executable).parent
cartpipe_command = str(bin_dir / "cartpipe")


def check(condition, message):
    if not condition:
        sys.exit(f"check_wheel: FAILED: {message}")
    print(f"check_wheel: ok: {message}")


def run(*args):
    completed = subprocess.run(args, capture_output=True, text=True, cwd=here)
    if completed.returncode != 0:
        sys.exit(f"check_wheel: FAILED: {' '.join(args)} exited {completed.returncode}\n{completed.stderr}")
    return completed.stdout


check(not any(here.iterdir()), f"working in an empty folder {here}")
wheel = Path(sys.argv[1])
top_level = {name.split("/", 1)[0] for name in zipfile.ZipFile(wheel).namelist()}
check(top_level == {"cartpipe", f"{wheel.name.split('-')[0]}-{wheel.name.split('-')[1]}.dist-info"},
      f"the wheel installs nothing but cartpipe ({sorted(top_level)})")

root = Path(sys.argv[2])
expected = {f"cartpipe/{p.relative_to(root / 'cartpipe')}" for p in (root / "cartpipe").rglob("*.py")}
expected |= {f"cartpipe/kernels/{p.name}" for p in (root / "kernels").glob("*.py")}
expected |= {f"cartpipe/pipelines/{p.name}" for p in (root / "pipelines").glob("*.yaml")}
expected = {name for name in expected if "__pycache__" not in name}
absent = sorted(expected - set(zipfile.ZipFile(wheel).namelist()))
check(not absent, f"the wheel holds every engine, kernel and pipeline file of the checkout (missing: {absent})")

import cartpipe  # noqa: E402

check(Path(cartpipe.__file__).resolve().is_relative_to(Path(sys.prefix).resolve()),
      f"cartpipe is imported from the venv ({cartpipe.__file__})")
imported = subprocess.run([sys.executable, "-c", "import kernels"], capture_output=True, text=True, cwd=here)
check(imported.returncode != 0 and "No module named 'kernels'" in imported.stderr, "`import kernels` fails")

from cartpipe.registry import default_registry  # noqa: E402

registry = default_registry()
check("builtin" in registry.loaded_sources and "stitch" in registry and "repair" in registry,
      f"built-in kernels register through the cartpipe.kernels entry point ({registry.loaded_sources})")

listing = run(cartpipe_command, "pipelines")
check(listing.split()[0] == "area" and "\nvolume " in listing, "`cartpipe pipelines` lists the built-in pipelines")
check("d0_mm  (float, default 2.0, unit mm" in run(cartpipe_command, "run", "volume", "--help"),
      "`cartpipe run volume --help` lists the params with units")

# The README's first command, without a checkout.
run(cartpipe_command, "synth", "layer", "--out", "demo")
truth = json.loads((here / "demo" / "truth.json").read_text())["truth"]["cartilage_volume"]["value"]
document = json.loads(run(cartpipe_command, "run", "volume", "demo", "--json"))
volume = document["results"]["volume"]["value"]
check(abs(volume - truth) < 0.005 * truth, f"`cartpipe run volume demo`: volume {volume:.2f} mm^3, truth {truth:.2f}")

result = cartpipe.run("volume", cartilage="demo/cartilage.ply", bone="demo/bone.ply")
check(result.results["volume"] == volume and result.units["volume"] == "mm^3",
      f"cartpipe.run('volume', ...) returns the same volume ({result.results['volume']:.2f} mm^3)")
check(result.meshes["closed"].is_watertight, "cartpipe.run's closed mesh is a watertight trimesh")

# pymeshlab is the repair extra, not installed here: repair says how to install it.
check("pip install 'cartpipe[repair]'" in run(cartpipe_command, "kernels", "repair"),
      "`cartpipe kernels repair` says how to install pymeshlab")
cleaned = subprocess.run([cartpipe_command, "run", "clean", "demo/bone.ply"], capture_output=True, text=True, cwd=here)
check(cleaned.returncode == 2 and "needs pymeshlab" in cleaned.stderr and "cartpipe[repair]" in cleaned.stderr,
      "without pymeshlab, the clean pipeline exits 2 saying how to install it")

# The thickness pipeline by name, its saved meshes outside the working folder: the test venv
# opens them with plyfile and VTK (.ci/check_saved_meshes.py), as MeshLab and ParaView users would.
if len(sys.argv) > 3:
    saved = Path(sys.argv[3])
    run(cartpipe_command, "run", "thickness", "demo", "--out", str(saved), "--json")
    check({"bone_thickness.ply", "bone_thickness.vtp", "results.json"} <= set(os.listdir(saved)),
          f"`cartpipe run thickness demo` saves the bone with its thickness field ({sorted(os.listdir(saved))})")

missing = subprocess.run([cartpipe_command, "run", "volume", "nowhere"], capture_output=True, text=True, cwd=here)
check(missing.returncode == 2 and missing.stderr.startswith("cartpipe: error:"), "a bad input exits 2 with one line")
check(sorted(os.listdir(here)) == ["demo"], "nothing but the specimen was written to the working folder")

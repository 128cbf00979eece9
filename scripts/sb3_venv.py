"""The throwaway virtual environments of the hand-run reference scripts: Stable-Baselines3's
(scripts/sb3_online.py, scripts/record_sb3_parity.py) by default, and any other pinned set
(scripts/sbx_throughput.py); pinned versions from the Python package index, under /tmp."""

import os
import subprocess
import sys

SB3 = "2.9.2"
TORCH = "2.15.0"
GYMNASIUM = "1.4.0"
MUJOCO = "3.17.0"
VENV = "/tmp/opac-sb3-venv"
PINS = [f"stable-baselines3=={SB3}", f"torch=={TORCH}", f"gymnasium[mujoco]=={GYMNASIUM}", f"mujoco=={MUJOCO}"]


def ensure_venv(script, venv=VENV, pins=PINS, extra_env=None):
    """Re-executes `script` inside `venv` (creating it and installing `pins` first), with
    `extra_env` added to its environment, from the venv's folder (MuJoCo writes
    MUJOCO_LOG.TXT in the working directory); returns at once when already inside. Path
    arguments stay valid: they are made absolute."""
    if os.environ.get("OPAC_VENV_INSIDE") == venv:
        return
    python = os.path.join(venv, "bin", "python")
    if not os.path.exists(python):
        subprocess.check_call([sys.executable, "-m", "venv", venv])
    subprocess.check_call([python, "-m", "pip", "install", "-q"] + pins)
    env = dict(os.environ, OPAC_VENV_INSIDE=venv, **(extra_env or {}))
    args = [os.path.abspath(a) if os.path.exists(a) or os.sep in a else a for a in sys.argv[1:]]
    sys.exit(subprocess.call([python, os.path.abspath(script)] + args, env=env, cwd=venv))

"""mujoco.mjx, imported quietly: it prints "Failed to import warp" to stdout when the optional
MuJoCo-Warp backend is absent (always, here), which would corrupt `--json` output. Imported first
by the packages that reach MJX (envs, and users through brax)."""

import contextlib
import io

with contextlib.redirect_stdout(io.StringIO()):
    import mujoco.mjx  # noqa: F401

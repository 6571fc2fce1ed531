"""liftjax: the LIFT experiments (contrastive EMG-decoder fine-tuning from a teacher) in JAX/MJX."""

import contextlib as _contextlib
import io as _io

__version__ = "0.1.0"

# mujoco.mjx prints "Failed to import warp" to stdout when the optional MuJoCo-Warp backend is
# absent (always, here); that would corrupt `--json` output, so the import is made quietly.
with _contextlib.redirect_stdout(_io.StringIO()):
    import mujoco.mjx  # noqa: F401

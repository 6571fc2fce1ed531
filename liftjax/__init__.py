"""liftjax: the LIFT experiments (contrastive EMG-decoder fine-tuning from a teacher) in JAX/MJX.

Importing the package loads nothing heavy (the CLI's --help and --version answer at once); its
subpackages load JAX and MJX as they are imported.
"""

__version__ = "0.1.0"

"""Whole-or-nothing output files: write a temporary file beside, then rename."""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path

from facemesh.errors import FacemeshError


@contextlib.contextmanager
def replacing(path):
    """Yield a temporary path beside ``path`` (same suffix); on success it
    replaces ``path``, on any error it is removed, so no half-written output
    is ever left.

    Raises
    ------
    FacemeshError
        When the folder does not exist or the file cannot be renamed.
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise FacemeshError("the output folder does not exist", path=path)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.{secrets.token_hex(4)}.tmp{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as exc:
        raise FacemeshError(f"cannot write: {exc.strerror or exc}", path=path) from None
    finally:
        tmp.unlink(missing_ok=True)

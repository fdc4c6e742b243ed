"""Domain errors.

Every error facemesh raises on bad input subclasses :class:`FacemeshError`,
which is a :class:`ValueError`.  Messages say what was expected and what was
received, and name the file when there is one, so the command line can print
them as one line.
"""

from __future__ import annotations

__all__ = [
    "FacemeshError",
    "CaptureFormatError",
    "TemplateError",
    "RegistrationError",
    "LabellingError",
    "MissingExtraError",
]


class FacemeshError(ValueError):
    """Base class of facemesh's errors on bad input.

    Parameters
    ----------
    message : str
        What was expected and what was received.
    path : str or os.PathLike, optional
        The file the problem is in; it is put in front of the message.
    """

    def __init__(self, message: str, *, path=None):
        self.path = None if path is None else str(path)
        self.problem = message
        super().__init__(f"{self.path}: {message}" if self.path else message)


class CaptureFormatError(FacemeshError):
    """A capture file cannot be read: wrong format, truncated, bad values."""


class TemplateError(FacemeshError):
    """A template is malformed or does not fit the data it is used with."""


class RegistrationError(FacemeshError):
    """No credible fit of a template to a frame of points was found."""


class LabellingError(FacemeshError):
    """A capture cannot be labelled with the given template."""


class MissingExtraError(ImportError):
    """An optional dependency is not installed.

    Parameters
    ----------
    package : str
        The import name that failed, e.g. ``"pyvista"``.
    extra : str
        The facemesh extra that installs it, e.g. ``"view"``.
    feature : str
        What needed it, e.g. ``"offscreen rendering"``.
    """

    def __init__(self, package: str, extra: str, feature: str):
        self.package, self.extra, self.feature = package, extra, feature
        super().__init__(
            f"{feature} needs {package}, which is not installed; "
            f"install it with: pip install 'facemesh[{extra}]'"
        )


def require(package: str, extra: str, feature: str):
    """Import an optional dependency or raise :class:`MissingExtraError`.

    Returns
    -------
    module
        The imported module.
    """
    import importlib

    try:
        return importlib.import_module(package)
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MissingExtraError(package, extra, feature) from exc

"""Errors raised for bad input. Each message names the file, topic or column and what to do."""

from __future__ import annotations


class SysidError(Exception):
    """Base of every user-facing error; the CLI prints it and exits 1."""


class IngestError(SysidError, ValueError):
    """A log cannot be read or mapped to the canonical dataset."""


class ProfileError(SysidError, ValueError):
    """A profile or mapping file is unknown or malformed."""


class SchemaError(SysidError, ValueError):
    """A dataset breaks the canonical schema (missing columns, non-uniform time, NaN, ...)."""


class VehicleError(SysidError, ValueError):
    """A vehicle file is missing or malformed."""


class FitError(SysidError, ValueError):
    """A model cannot be fitted on the data given."""


class NotFittedError(SysidError, AttributeError):
    """A model was used before `fit` (or `load`, or `from_params`)."""


class ModelInputError(SysidError, ValueError):
    """Arrays given to a model have the wrong shape or the model does not accept them."""


class ModelFileError(SysidError, ValueError):
    """A model folder is missing, malformed, of an unknown family, or its weights do not match."""

"""Every public function of the API documents each of its parameters (numpydoc).

After python-control's ``docstrings_test.py``: the public API is what each package's ``__all__``
re-exports; a parameter missing from the ``Parameters`` section fails, so the documentation
cannot drift from a signature unnoticed.
"""

from __future__ import annotations

import importlib
import inspect
import re

import pytest

PUBLIC_PACKAGES = (
    "sysid",
    "sysid.atomic",
    "sysid.batch",
    "sysid.control",
    "sysid.dataset_meta",
    "sysid.readers.rosbag",
    "sysid.models",
    "sysid.prep.derivatives",
    "sysid.report",
    "sysid.sim",
    "sysid.validate",
    "sysid.validate.scp",
    "sysid.trajopt",
)
# A section header in numpydoc: a name, then a line of dashes.
SECTION = re.compile(r"^\s*([A-Z][A-Za-z ]+)\n\s*-{3,}\s*$", re.MULTILINE)


def _public_callables() -> list[tuple[str, object]]:
    found: dict[str, object] = {}
    for package in PUBLIC_PACKAGES:
        module = importlib.import_module(package)
        for name in getattr(module, "__all__", ()):
            obj = getattr(module, name)
            if inspect.isfunction(obj):
                found[f"{obj.__module__}.{obj.__qualname__}"] = obj
            elif inspect.isclass(obj) and not issubclass(obj, BaseException):
                for attr, member in vars(obj).items():
                    is_api = attr == "__init__" or not attr.startswith("_")
                    # Only the project's own functions: a Protocol class gets typing's
                    # placeholder ``__init__(self, *args, **kwargs)``, which is no constructor
                    # of ours (a Protocol cannot be instantiated).
                    if isinstance(member, classmethod | staticmethod):
                        member = member.__func__
                    ours = getattr(member, "__module__", None) == obj.__module__
                    if inspect.isfunction(member) and is_api and ours:
                        found[f"{obj.__module__}.{obj.__qualname__}.{attr}"] = member
    return sorted(found.items())


def _documented_parameters(doc: str, sections: tuple[str, ...]) -> set[str]:
    """Names listed in the given sections of a numpydoc docstring."""
    headers = list(SECTION.finditer(doc))
    names: set[str] = set()
    for i, header in enumerate(headers):
        if header.group(1).strip() in sections:
            end = headers[i + 1].start() if i + 1 < len(headers) else len(doc)
            body = doc[header.end() : end]
            entries = re.findall(r"^\s{0,8}([*\w][\w, *]*?)\s*(?::.*)?$", body, re.MULTILINE)
            names |= {n.strip("* ") for entry in entries for n in entry.split(",")}
    return names


def _undocumented(func: object) -> list[str]:
    signature = inspect.signature(func)
    wanted = [
        p.name
        for p in signature.parameters.values()
        if p.name not in ("self", "cls") and not p.name.startswith("_")
    ]
    if not wanted:
        return []
    doc = inspect.getdoc(func) or ""
    sections: tuple[str, ...] = ("Parameters", "Other Parameters")
    if func.__name__ == "__init__":
        # Constructors are documented on the class, as numpydoc does; a dataclass's fields
        # under "Attributes".
        owner = inspect.getmodule(func)
        cls = getattr(owner, func.__qualname__.split(".")[0], None)
        doc = inspect.getdoc(cls) or ""
        sections += ("Attributes",)
    documented = _documented_parameters(doc, sections)
    return [name for name in wanted if name not in documented]


CALLABLES = _public_callables()


def test_the_public_api_is_found():
    assert len(CALLABLES) > 30


@pytest.mark.parametrize(("name", "func"), CALLABLES, ids=[n for n, _ in CALLABLES])
def test_public_function_documents_every_parameter(name: str, func: object):
    missing = _undocumented(func)
    assert not missing, f"{name}: document {', '.join(missing)} under 'Parameters'"

"""Frozen records that are cheap to build: the result types a solve or a readout makes per call.

A frozen dataclass's own ``__init__`` stores each field by ``object.__setattr__`` (its
``__setattr__`` refuses), about 0.3 µs a field here: 4 µs for a 12-field record, a fifth
of a solve's whole fixed cost. :func:`quick_init` gives the class an ``__init__`` with the
same signature and defaults that writes the fields into the instance's ``__dict__`` in one
go. Everything else (immutability, ``eq``, ``repr``, ``replace``) is the dataclass's own.
"""

from __future__ import annotations

import dataclasses


def quick_init(cls):
    """Class decorator, under ``@dataclass(frozen=True)``: the same ``__init__``, faster.

    Only for plain records: every field in ``__init__``, defaults immutable (no factories),
    no ``__post_init__``, no ``__slots__``.
    """
    fields = dataclasses.fields(cls)
    if (hasattr(cls, "__post_init__") or hasattr(cls, "__slots__")
            or any(not f.init or f.default_factory is not dataclasses.MISSING for f in fields)):
        raise TypeError(f"quick_init: {cls.__name__} is not a plain record")
    defaults = {f"_d_{f.name}": f.default for f in fields if f.default is not dataclasses.MISSING}
    params = ", ".join(f.name + (f"=_d_{f.name}" if f"_d_{f.name}" in defaults else "")
                       for f in fields)
    values = ", ".join(f"{f.name!r}: {f.name}" for f in fields)
    source = f"def __init__(self, {params}):\n    self.__dict__.update({{{values}}})\n"
    namespace: dict = {}
    exec(source, defaults, namespace)   # noqa: S102 (source built from field names only)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init
    return cls

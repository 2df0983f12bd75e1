"""Read untrusted pickles (the released VIMA data) without executing any code they reference.

A pickle is a program: REDUCE calls whatever callable `find_class` returned. The released trajectories reference
modules that are not installed (`vimasim`, `omegaconf`) and callables such as `functools.partial`, and a hostile
file could reference `os.system`. So `find_class` here resolves only a short allow-list of constructors that
build plain data (numpy arrays and dtypes, a few builtins), maps the globals of the packages the released data
is made of (`RECORDABLE`: OmegaConf, VIMA's simulator, `functools.partial`, `typing`) to an inert `Placeholder`
subclass that only records what it was given, and refuses every other global wherever it appears (`os.system`,
`builtins.eval`, ...): such a reference has no business in trajectory data, and recording it would let its
argument pass for data (a one-argument placeholder reads back as that argument). `to_plain` then turns the
placeholders whose content is recoverable (OmegaConf containers, enums, named tuples) into plain Python values."""

from __future__ import annotations

import io
import os
import pickle
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy._core import multiarray as _np_multiarray
from numpy._core import numeric as _np_numeric

# Limits on what one file may make, so that a small hostile pickle cannot take unbounded time or memory. The
# released trajectories' largest file is 2.1 MB, with at most 146 containers (the seven files of the VIMA sample).
MAX_PICKLE_BYTES = 64 << 20  # the file, refused before it is read; bounds what the C unpickler can build
MAX_ALLOC_BYTES = 256 << 20  # memory the allow-listed constructors may allocate from a size argument
MAX_OBJECTS = 2_000_000  # distinct containers and placeholders
MAX_CONTAINER = 1_000_000  # items in one list, tuple, dict or set
MAX_EXPANDED = 5_000_000  # nodes once shared references are expanded: what a walk such as `to_plain` visits


class UnsafePickleError(pickle.UnpicklingError):
    """The pickle asked for something this loader refuses (persistent ids, a non-ndarray array class, ...)."""


class Placeholder:
    """An inert stand-in for an object of a class that is not on the allow-list.

    It records the constructor arguments, the state and any appended items, and has no behaviour: nothing
    the pickle names is ever imported or called. Subclasses are created per (module, name)."""

    module: str = ""
    name: str = ""

    def __new__(cls, *args: Any, **kwargs: Any) -> Placeholder:
        self = object.__new__(cls)
        object.__setattr__(self, "_ph", {"args": args, "kwargs": kwargs, "state": None, "items": [], "dict": {}})
        return self

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        """Accept and ignore: the arguments were already recorded by __new__."""

    def __setstate__(self, state: Any) -> None:
        self._ph["state"] = state

    def append(self, item: Any) -> None:
        self._ph["items"].append(item)

    def extend(self, items: Any) -> None:
        self._ph["items"].extend(items)

    def __setitem__(self, key: Any, value: Any) -> None:
        self._ph["dict"][key] = value

    @property
    def args(self) -> tuple:
        return self._ph["args"]

    @property
    def kwargs(self) -> dict:
        return self._ph["kwargs"]

    @property
    def state(self) -> Any:
        return self._ph["state"]

    @property
    def items(self) -> list:
        return self._ph["items"]

    @property
    def dict_items(self) -> dict:
        return self._ph["dict"]

    @classmethod
    def qualname(cls) -> str:
        return f"{cls.module}.{cls.name}"

    def __repr__(self) -> str:
        return f"<Placeholder {self.qualname()} args={self.args!r}>"


_PLACEHOLDER_TYPES: dict[tuple[str, str], type[Placeholder]] = {}


def placeholder_type(module: str, name: str) -> type[Placeholder]:
    """One Placeholder subclass per global name, so `isinstance`/`qualname` tell placeholders apart."""
    key = (module, name)
    if key not in _PLACEHOLDER_TYPES:
        _PLACEHOLDER_TYPES[key] = type(
            f"Placeholder[{module}.{name}]", (Placeholder,), {"module": module, "name": name}
        )
    return _PLACEHOLDER_TYPES[key]


class LimitError(UnsafePickleError):
    """The pickle would make more than a limit allows (objects, container items, allocated bytes)."""


class _Budget:
    """Bytes allocated from size arguments during one load (thread-local enough: one load per unpickler)."""

    def __init__(self) -> None:
        self.left = MAX_ALLOC_BYTES

    def take(self, nbytes: int, what: str) -> None:
        if nbytes > self.left:
            raise LimitError(f"{what} would allocate {nbytes:,} bytes, past the {MAX_ALLOC_BYTES:,}-byte limit")
        self.left -= nbytes


_budget = _Budget()


def _array_bytes(shape: Any, dtype: Any) -> int:
    dims = (shape,) if isinstance(shape, int) else tuple(shape) if isinstance(shape, (tuple, list)) else None
    if dims is None or not all(isinstance(d, int) and d >= 0 for d in dims):
        raise UnsafePickleError(f"array shape {shape!r} refused")
    n = 1
    for d in dims:
        n *= d
    return n * np.dtype(dtype if dtype is not None else float).itemsize


def _ndarray(shape: Any, dtype: Any = None, *args: Any) -> np.ndarray:
    """`numpy.ndarray(shape, dtype)` with its allocation counted against the load's budget."""
    if args:
        raise UnsafePickleError("numpy.ndarray with a buffer argument refused")
    _budget.take(_array_bytes(shape, dtype), "numpy.ndarray")
    return np.ndarray(shape, dtype)


def _bytearray(*args: Any) -> bytearray:
    """`bytearray(...)`: an int argument allocates that many bytes, so it is counted against the budget."""
    if args and isinstance(args[0], int):
        _budget.take(args[0], "bytearray")
    return bytearray(*args)


def _reconstruct(cls: Any, shape: Any, dtype: Any) -> np.ndarray:
    """numpy's array-unpickling entry point, restricted to plain ndarrays (no subclass constructors)."""
    if cls is not np.ndarray and cls is not _ndarray:
        raise UnsafePickleError(f"array reconstruction for {cls!r} refused: only numpy.ndarray is allowed")
    _budget.take(_array_bytes(shape, np.uint8), "numpy array reconstruction")
    return _np_multiarray._reconstruct(np.ndarray, shape, dtype)


def _frombuffer(buf: Any, dtype: Any, shape: Any, order: Any) -> np.ndarray:
    """numpy's protocol-5 array entry point; the buffer must be plain bytes."""
    if not isinstance(buf, (bytes, bytearray)) or not isinstance(dtype, np.dtype):
        raise UnsafePickleError("numpy _frombuffer with a non-bytes buffer or non-dtype refused")
    return _np_numeric._frombuffer(buf, dtype, shape, order)


def _scalar(dtype: Any, *data: Any) -> Any:
    """numpy scalar reconstruction; object-dtype scalars are refused since they carry arbitrary objects."""
    if not isinstance(dtype, np.dtype) or dtype.hasobject:
        raise UnsafePickleError(f"numpy scalar of dtype {dtype!r} refused")
    return _np_multiarray.scalar(dtype, *data)


def _defaultdict(*_factory: Any) -> dict:
    """A defaultdict becomes a plain dict: the factory would be a callable taken from the file."""
    return {}


_NUMPY_FUNCS: dict[str, Callable[..., Any]] = {"_reconstruct": _reconstruct, "scalar": _scalar}
_ALLOWED: dict[tuple[str, str], Any] = {
    ("numpy", "ndarray"): _ndarray,
    ("numpy", "dtype"): np.dtype,
    ("collections", "OrderedDict"): OrderedDict,
    ("collections", "defaultdict"): _defaultdict,
    ("builtins", "set"): set,
    ("builtins", "frozenset"): frozenset,
    ("builtins", "slice"): slice,
    ("builtins", "complex"): complex,
    ("builtins", "bytearray"): _bytearray,
    # Type objects appear as values (OmegaConf metadata `key_type`); calling them only builds plain values.
    ("builtins", "list"): list,
    ("builtins", "dict"): dict,
    ("builtins", "int"): int,
    ("builtins", "float"): float,
    ("builtins", "str"): str,
    ("builtins", "bool"): bool,
    ("builtins", "tuple"): tuple,
}
for _mod in ("numpy.core.multiarray", "numpy._core.multiarray"):
    for _name, _fn in _NUMPY_FUNCS.items():
        _ALLOWED[(_mod, _name)] = _fn
for _mod in ("numpy.core.numeric", "numpy._core.numeric"):
    _ALLOWED[(_mod, "_frombuffer")] = _frombuffer


# Globals recorded as placeholders: module prefixes (with the dot) and exact names. Everything else is blocked.
RECORDABLE_PREFIXES = ("omegaconf.", "vimasim.", "vima_bench.", "vima.")
RECORDABLE_NAMES = frozenset({"functools.partial", "typing.Any"})


class BlockedCallError(UnsafePickleError):
    """The pickle references a global outside the allow-list and the recordable packages (e.g. os.system)."""


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickler whose globals are the allow-list above or inert placeholders of the recordable packages; any
    other global, and persistent ids, are refused."""

    def find_class(self, module: str, name: str) -> Any:
        allowed = _ALLOWED.get((module, name))
        if allowed is not None:
            return allowed
        qual = f"{module}.{name}"
        if qual in RECORDABLE_NAMES or qual.startswith(RECORDABLE_PREFIXES):
            return placeholder_type(module, name)
        raise BlockedCallError(
            f"blocked callable {qual} (only numpy, builtin containers, OmegaConf and VIMA's "
            "own classes may appear in VIMA data)"
        )

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafePickleError(f"persistent id {pid!r} refused")


def loads(data: bytes) -> Any:
    """Unpickle bytes with the restricted unpickler, then check the result against the object limits (in time
    linear in its distinct objects). Any failure surfaces as pickle.UnpicklingError (LimitError past a limit)."""
    if len(data) > MAX_PICKLE_BYTES:
        raise LimitError(f"{len(data):,} bytes exceeds the {MAX_PICKLE_BYTES:,}-byte limit")
    global _budget
    _budget = _Budget()
    try:
        obj = RestrictedUnpickler(io.BytesIO(data)).load()
    except pickle.UnpicklingError:
        raise
    except MemoryError as exc:
        raise LimitError("out of memory while unpickling") from exc
    except Exception as exc:  # EOFError, TypeError from a malformed REDUCE, ValueError from numpy, ...
        raise pickle.UnpicklingError(f"{type(exc).__name__}: {exc}") from exc
    check_limits(obj)
    return obj


def _children(obj: Any) -> list[Any] | None:
    """The values a walk goes into (None for a leaf): container items, a placeholder's recorded parts."""
    if isinstance(obj, dict):
        return [*obj.keys(), *obj.values()]
    if isinstance(obj, (list, tuple, set, frozenset)):
        return list(obj)
    if isinstance(obj, Placeholder):
        ph = obj._ph
        return [
            *ph["args"],
            *ph["kwargs"].values(),
            ph["state"],
            *ph["items"],
            *ph["dict"].keys(),
            *ph["dict"].values(),
        ]
    return None


def check_limits(root: Any) -> None:
    """Refuse a structure with more than MAX_OBJECTS distinct containers, a container of more than MAX_CONTAINER
    items, or more than MAX_EXPANDED nodes once shared references are expanded (a list holding one list twice,
    forty levels deep, is 80 objects and 2**40 leaves: every walk over it would never end). One iterative pass over
    the distinct objects, each counted once with its expanded size memoised; a reference back into an object
    still being walked (a cycle) counts as one node, as `to_plain` turns it into "<cycle>"."""
    size: dict[int, int] = {}
    active: set[int] = set()
    stack: list[tuple[Any, list[Any] | None]] = [(root, None)]
    while stack:
        obj, kids = stack[-1]
        if kids is None:
            children = _children(obj)
            if children is None or id(obj) in size:
                stack.pop()
                continue
            if len(children) > MAX_CONTAINER:
                raise LimitError(f"a {type(obj).__name__} of {len(children):,} items, past the {MAX_CONTAINER:,} limit")
            if len(size) + len(active) >= MAX_OBJECTS:
                raise LimitError(f"more than {MAX_OBJECTS:,} objects")
            active.add(id(obj))
            stack[-1] = (obj, children)
            for child in children:
                if _children(child) is not None and id(child) not in size and id(child) not in active:
                    stack.append((child, None))
            continue
        stack.pop()
        active.discard(id(obj))
        total = 1 + sum(size.get(id(c), 1) for c in kids)
        if total > MAX_EXPANDED:
            raise LimitError(f"more than {MAX_EXPANDED:,} nodes once shared references are expanded")
        size[id(obj)] = total


def load_file(path: str) -> Any:
    """Unpickle a file with the restricted unpickler, refusing absurd sizes before reading. A refusal names
    the file: UnsafePickleError (BlockedCallError for a blocked global) with the path in front."""
    size = os.path.getsize(path)
    if size > MAX_PICKLE_BYTES:
        raise LimitError(f"{path}: {size:,} bytes exceeds the {MAX_PICKLE_BYTES:,}-byte limit")
    with open(path, "rb") as fh:
        data = fh.read()
    try:
        return loads(data)
    except UnsafePickleError as exc:
        raise type(exc)(f"{path}: {exc}") from exc


# Named tuples whose field names the released data relies on; other argument-only placeholders become lists.
_KNOWN_FIELDS: dict[str, tuple[str, ...]] = {"SizeRange": ("low", "high")}
_OMEGACONF_CONTAINERS = ("omegaconf.listconfig.ListConfig", "omegaconf.dictconfig.DictConfig")


def to_plain(obj: Any) -> Any:
    """Replace placeholders by the plain value their recorded state reveals, recursively.

    - OmegaConf ListConfig / DictConfig -> list / dict of their `_content`; value nodes -> their `_val`
      (the `_parent` back-links, which point at the whole generator config, are not followed);
    - enum-like placeholders (one constructor argument, no state) -> that value;
    - known named tuples -> dicts with their field names; other argument-only placeholders -> list of args;
    - `functools.partial` -> {"callable": "module.name", "args": [...], "kwargs": {...}};
    - placeholder classes and type objects used as values -> their qualified name;
    - anything else -> {"placeholder": "module.name", "args": [...], "state": ...}.
    Containers and numpy arrays are kept; cycles become the string "<cycle>"."""
    return _plain(obj, set())


def _plain(obj: Any, active: set[int]) -> Any:
    if isinstance(obj, (str, bytes, int, float, bool, type(None), np.ndarray, np.generic)):
        return obj
    if isinstance(obj, type):
        return obj.qualname() if issubclass(obj, Placeholder) else obj.__name__
    if id(obj) in active:
        return "<cycle>"
    active.add(id(obj))
    try:
        if isinstance(obj, dict):
            return {_plain(k, active): _plain(v, active) for k, v in obj.items()}
        if isinstance(obj, list):
            return [_plain(v, active) for v in obj]
        if isinstance(obj, tuple):
            return tuple(_plain(v, active) for v in obj)
        if isinstance(obj, (set, frozenset)):
            return type(obj)(_plain(v, active) for v in obj)
        if isinstance(obj, Placeholder):
            return _plain_placeholder(obj, active)
        return obj
    finally:
        active.discard(id(obj))


def _plain_placeholder(obj: Placeholder, active: set[int]) -> Any:
    qual, state = obj.qualname(), obj.state
    if qual.startswith("omegaconf."):
        if isinstance(state, dict) and "_content" in state and qual in _OMEGACONF_CONTAINERS:
            return _plain(state["_content"], active)
        if isinstance(state, dict) and "_val" in state:
            return _plain(state["_val"], active)
    if qual == "functools.partial" and isinstance(state, tuple) and len(state) >= 3:
        func, args, kwargs = state[0], state[1], state[2]
        return {
            "callable": _plain(func, active),
            "args": _plain(list(args or ()), active),
            "kwargs": _plain(dict(kwargs or {}), active),
        }
    if state is None and not obj.items and not obj.dict_items and not obj.kwargs:
        args = obj.args
        if obj.name in _KNOWN_FIELDS and len(args) == len(_KNOWN_FIELDS[obj.name]):
            return {k: _plain(v, active) for k, v in zip(_KNOWN_FIELDS[obj.name], args)}
        if len(args) == 1:
            return _plain(args[0], active)
        return [_plain(a, active) for a in args]
    return {"placeholder": qual, "args": _plain(list(obj.args), active), "state": _plain(state, active)}

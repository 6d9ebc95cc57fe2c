"""Read plain data from a pickle without executing it.

Some source formats store small structures as pickles (TCDM's ``s_0``: a dict of pregrasp states
saved with ``np.save`` as a 0-d object array). This module reads such a stream opcode by opcode
(:func:`pickletools.genops` parses the opcodes, it runs nothing) and rebuilds the value itself.
It never calls ``pickle.load``/``loads``/``Unpickler`` or ``numpy.load(allow_pickle=True)``.

Accepted (protocols 2 to 5, as CPython's pickler and numpy write them):

- ``dict`` (``str`` keys only), ``list``, ``tuple``, ``str``, ``int``, ``float``, ``bool``, ``None``;
- numpy arrays and numpy scalars of the dtypes in :data:`NUMERIC_DTYPES` (bool, int8..64,
  uint8..64, float16/32/64, either byte order), in numpy's own pickle forms:
  ``numpy.core.multiarray._reconstruct`` (or ``numpy._core``) + ``numpy.ndarray`` + ``numpy.dtype``
  + a BUILD state ``(1, shape, dtype, fortran, bytes)``; ``multiarray.scalar(dtype, bytes)``;
  protocol 5's in-band ``numeric._frombuffer(buffer, dtype, shape, order[, axis_order])``; and
  protocol 2's ``_codecs.encode(str, 'latin1')`` / ``bytes()`` spelling of the raw bytes;
- from :func:`read_npy_data` only: the 0-d object array ``np.save`` wraps the whole value in,
  whose pickled data is a one-item list (never raw bytes); it is unwrapped to its item. A numeric
  ``.npy`` (:func:`read_npy_data`, :func:`read_npy_array`) is read without pickle, its byte count
  checked against its header before anything is allocated.

Arrays are rebuilt here with ``np.frombuffer(copy of the bytes, dtype).reshape(shape, order)``,
after checking that the shape has at most :data:`MAX_DIMS` non-negative dimensions and at most
:data:`MAX_ELEMENTS` elements, that the byte count is exactly elements × itemsize, and that bool
bytes are 0 or 1.

Refused with a one-line :class:`~dexbench.errors.ReferenceFormatError` (naming the source, the
cause and the fix): every other global (``os.system``, ``builtins.eval``, ``numpy.load``, ...),
REDUCE of anything but the constructors above, object dtype anywhere but the ``np.save`` wrapper
(in particular an object array built from raw bytes: numpy would read those bytes as pointers),
other dtypes, INST/OBJ/NEWOBJ, persistent ids, the extension registry, out-of-band buffers, sets,
bytes as values, non-``str`` dict keys, memo reads of unknown or unfinished entries, nesting deeper
than :data:`MAX_DEPTH` (cycles included), more than :data:`MAX_ITEMS` values, and truncated or
malformed streams (also bytes after STOP).

Why: a pickle is a program. A restricted ``pickle.Unpickler`` still lets the allowed globals
(numpy's array reconstruction) be combined into objects numpy itself cannot check, such as an
object array whose "pointers" come from the file, and reading those crashes the process. Here no
code from the file runs, no object is built but the plain values above, and every array's memory
is a fresh copy of bytes that were counted first, so a hostile file can only be refused.
"""

from __future__ import annotations

import io
import math
import pickletools
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from dexbench.errors import ReferenceFormatError

NUMERIC_DTYPES = frozenset({"b1", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "f2", "f4", "f8"})
"""Array and scalar dtypes accepted (numpy's pickled dtype strings, byte order kept apart)."""
OBJECT_DTYPES = frozenset({"O4", "O8"})
"""The object dtype, accepted only as ``np.save``'s 0-d wrapper in :func:`read_npy_data`."""
MAX_DIMS = 32
"""Most dimensions of an array (numpy's own limit is 64)."""
MAX_ELEMENTS = 10**9
"""Most elements of one array."""
MAX_DEPTH = 100
"""Deepest nesting of containers (a cycle counts as infinitely deep)."""
MAX_ITEMS = 1_000_000
"""Most values (containers, leaves, shared ones counted each time) in the result."""
MAX_PROTOCOL = 5
DEFAULT_FIX = ("do not trust the file: re-download it, or re-export it with plain data only (dicts, "
               "lists, numbers, numeric numpy arrays)")


class _Refused(Exception):
    """Why a stream is refused; ``corrupt`` for malformed streams, else not plain data."""

    def __init__(self, cause: str, corrupt: bool = False) -> None:
        super().__init__(cause)
        self.cause = cause
        self.corrupt = corrupt


# ---------------------------------------------------------------------- intermediate values
@dataclass(frozen=True)
class _Global:
    """An allowed global, by what it builds (never the Python object itself)."""

    kind: str
    qualname: str


class _DtypeStub:
    """``numpy.dtype(descr, ...)`` before its BUILD state (the byte order) arrives."""

    def __init__(self, descr: str) -> None:
        self.descr = descr
        self.value: np.dtype | None = None


class _ArrayStub:
    """``_reconstruct(ndarray, ...)`` before its BUILD state (shape, dtype, data) arrives."""

    def __init__(self) -> None:
        self.value: np.ndarray | _ObjectWrapper | None = None


@dataclass
class _ObjectWrapper:
    """``np.save``'s 0-d object array around the whole value."""

    item: Any


_STUBS = (_DtypeStub, _ArrayStub)

_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"): "reconstruct",
    ("numpy._core.multiarray", "_reconstruct"): "reconstruct",
    ("numpy", "ndarray"): "ndarray",
    ("numpy", "dtype"): "dtype",
    ("numpy.core.multiarray", "scalar"): "scalar",
    ("numpy._core.multiarray", "scalar"): "scalar",
    ("numpy.core.numeric", "_frombuffer"): "frombuffer",
    ("numpy._core.numeric", "_frombuffer"): "frombuffer",
    ("_codecs", "encode"): "latin1_bytes",  # protocol 2 spells bytes b as encode(str(b, 'latin1'))
    ("builtins", "bytes"): "empty_bytes",  # ... and b'' as bytes()
    ("__builtin__", "bytes"): "empty_bytes",
}

_WHY_NOT = {
    "INST": "it builds an instance of a class", "OBJ": "it builds an instance of a class",
    "NEWOBJ": "it builds an instance of a class", "NEWOBJ_EX": "it builds an instance of a class",
    "PERSID": "it asks for a persistent object", "BINPERSID": "it asks for a persistent object",
    "EXT1": "it reads the extension registry", "EXT2": "it reads the extension registry",
    "EXT4": "it reads the extension registry",
    "NEXT_BUFFER": "it wants an out-of-band buffer, which a file cannot hold",
    "READONLY_BUFFER": "it wants an out-of-band buffer, which a file cannot hold",
    "EMPTY_SET": "sets are not plain data", "ADDITEMS": "sets are not plain data",
    "FROZENSET": "sets are not plain data",
    "LONG4": "integers of more than 255 bytes are not plain data",
}


def _is_int_in(value: Any, allowed: tuple[int, ...]) -> bool:
    """``value`` is an int (not a bool, not a numpy value) among ``allowed``."""
    return type(value) is int and value in allowed


def _what(value: object) -> str:
    """What ``value`` is, for a message: a type name, a global's name, or a numpy value under way."""
    if isinstance(value, _Global):
        return value.qualname
    if isinstance(value, _ArrayStub | _DtypeStub):
        return "numpy " + ("array" if isinstance(value, _ArrayStub) else "dtype") + " being built"
    if isinstance(value, _ObjectWrapper):
        return "object-dtype array"
    return type(value).__name__


def _text(value: object, limit: int = 60) -> str:
    """``value`` for a one-line message: printable ASCII, at most ``limit`` characters. Only strings,
    numbers and tuples of ints are written out (a container from the file may be nested too deep to
    print); anything else is named by :func:`_what`."""
    flat = type(value) is tuple and all(type(v) is int for v in value)
    s = str(value) if flat or type(value) in (str, int, float, bool) else _what(value)
    if not (s.isascii() and s.isprintable()):
        s = ascii(s)[1:-1]
    return s if len(s) <= limit else s[: limit - 3] + "..."


# ---------------------------------------------------------------------- the opcode machine
class _Machine:
    """Stack, mark stack and memo of a pickle stream, with one handler per accepted opcode."""

    def __init__(self, allow_object_wrapper: bool) -> None:
        self.stack: list[Any] = []
        self.marks: list[list[Any]] = []
        self.memo: dict[int, Any] = {}
        self.allow_object_wrapper = allow_object_wrapper

    # stack helpers
    def push(self, value: Any) -> None:
        self.stack.append(value)

    def pop(self) -> Any:
        if not self.stack:
            raise _Refused("stack underflow", corrupt=True)
        return self.stack.pop()

    def top(self) -> Any:
        if not self.stack:
            raise _Refused("stack underflow", corrupt=True)
        return self.stack[-1]

    def pop_mark(self) -> list[Any]:
        if not self.marks:
            raise _Refused("no MARK before a mark-terminated opcode", corrupt=True)
        items, self.stack = self.stack, self.marks.pop()
        return items

    def pop_n(self, n: int) -> list[Any]:
        items = [self.pop() for _ in range(n)]
        return items[::-1]

    # the run
    def run(self, data: bytes) -> Any:
        for name, arg, pos in _opcodes(data):
            if name == "STOP":
                return self.stop(pos, len(data))
            handler = _HANDLERS.get(name)
            if handler is None:
                why = _WHY_NOT.get(name, "plain data does not use it")
                raise _Refused(f"opcode {name} at byte {pos}: {why}")
            handler(self, arg)
        raise _Refused("no STOP opcode", corrupt=True)  # pragma: no cover - genops raises first

    def stop(self, pos: int, size: int) -> Any:
        if pos + 1 != size:
            raise _Refused(f"{size - pos - 1} bytes after STOP", corrupt=True)
        if self.marks or len(self.stack) != 1:
            raise _Refused("STOP with an unbalanced stack", corrupt=True)
        return self.stack[0]


def _opcodes(data: bytes) -> Iterator[tuple[str, Any, int]]:
    """(name, argument, byte offset) of each opcode; a malformed stream is a corrupt refusal."""
    ops = pickletools.genops(io.BytesIO(data))
    while True:
        try:
            op, arg, pos = next(ops)
        except StopIteration:
            return
        except Exception as exc:  # genops only parses: any error means a malformed stream
            raise _Refused(f"truncated or malformed stream: {_text(str(exc), 100)}", corrupt=True) from None
        yield op.name, arg, int(pos or 0)


# ---------------------------------------------------------------------- opcode handlers
def _proto(m: _Machine, arg: int) -> None:
    if not 2 <= arg <= MAX_PROTOCOL:
        raise _Refused(f"pickle protocol {arg} (only 2 to {MAX_PROTOCOL})", corrupt=arg > MAX_PROTOCOL)


def _nothing(m: _Machine, arg: Any) -> None:
    """FRAME: a read-ahead hint, nothing to do."""


def _push_arg(m: _Machine, arg: Any) -> None:
    m.push(arg)


def _constant(value: Any) -> Callable[[_Machine, Any], None]:
    return lambda m, arg: m.push(value)


def _mark(m: _Machine, arg: Any) -> None:
    m.marks.append(m.stack)
    m.stack = []


def _tuple_n(n: int) -> Callable[[_Machine, Any], None]:
    return lambda m, arg: m.push(tuple(m.pop_n(n)))


def _the_list(m: _Machine, opcode: str) -> list:
    target = m.top()
    if type(target) is not list:
        raise _Refused(f"{opcode} onto a {_what(target)}, not a list")
    return target


def _append(m: _Machine, arg: Any) -> None:
    value = m.pop()
    _the_list(m, "APPEND").append(value)


def _appends(m: _Machine, arg: Any) -> None:
    items = m.pop_mark()
    _the_list(m, "APPENDS").extend(items)


def _set_items(target: Any, items: list[Any], opcode: str) -> None:
    if type(target) is not dict:
        raise _Refused(f"{opcode} onto a {_what(target)}, not a dict")
    if len(items) % 2:
        raise _Refused(f"{opcode} with an odd number of keys and values", corrupt=True)
    for key, value in zip(items[::2], items[1::2], strict=True):
        if type(key) is not str:
            raise _Refused(f"a dict key of type {_what(key)} (only str keys)")
        target[key] = value


def _dict(m: _Machine, arg: Any) -> None:
    d: dict[str, Any] = {}
    _set_items(d, m.pop_mark(), "DICT")
    m.push(d)


def _setitem(m: _Machine, arg: Any) -> None:
    key_value = m.pop_n(2)
    _set_items(m.top(), key_value, "SETITEM")


def _setitems(m: _Machine, arg: Any) -> None:
    items = m.pop_mark()
    _set_items(m.top(), items, "SETITEMS")


def _global(module: Any, name: Any) -> _Global:
    kind = _GLOBALS.get((module, name))
    if kind is None:
        raise _Refused(f"global {_text(module)}.{_text(name)}: only numpy's array reconstruction is "
                       "allowed, no other code")
    return _Global(kind, f"{module}.{name}")


def _global_op(m: _Machine, arg: str) -> None:
    module, _, name = arg.partition(" ")
    m.push(_global(module, name))


def _stack_global(m: _Machine, arg: Any) -> None:
    module, name = m.pop_n(2)
    if type(module) is not str or type(name) is not str:
        raise _Refused("STACK_GLOBAL of non-str names", corrupt=True)
    m.push(_global(module, name))


def _memo_put(m: _Machine, arg: int) -> None:
    m.memo[arg] = m.top()


def _memoize(m: _Machine, arg: Any) -> None:
    m.memo[len(m.memo)] = m.top()


def _memo_get(m: _Machine, arg: int) -> None:
    if arg not in m.memo:
        raise _Refused(f"memo entry {arg} read before it was stored")
    value = m.memo[arg]
    if isinstance(value, _STUBS):
        if value.value is None:
            raise _Refused(f"memo entry {arg} is a numpy object read before it was built")
        value = value.value
    m.push(value)


def _reduce(m: _Machine, arg: Any) -> None:
    func, args = m.pop_n(2)
    if not isinstance(func, _Global):
        raise _Refused(f"REDUCE calls a {_what(func)}, not an allowed numpy constructor")
    if type(args) is not tuple:
        raise _Refused(f"REDUCE of {func.qualname} with a {_what(args)} of arguments")
    m.push(_CONSTRUCTORS[func.kind](m, func, args))


def _build(m: _Machine, arg: Any) -> None:
    state = m.pop()
    target = m.pop()
    if isinstance(target, _DtypeStub) and target.value is None:
        target.value = _dtype_from_state(target.descr, state)
    elif isinstance(target, _ArrayStub) and target.value is None:
        target.value = _array_from_state(state, m.allow_object_wrapper)
    else:
        raise _Refused(f"BUILD of a {_what(target)} (only a new numpy array or dtype takes a state)")
    m.push(target.value)


def _pop_op(m: _Machine, arg: Any) -> None:
    m.pop()


def _pop_mark_op(m: _Machine, arg: Any) -> None:
    m.pop_mark()


_HANDLERS: dict[str, Callable[[_Machine, Any], None]] = {
    "PROTO": _proto, "FRAME": _nothing, "MARK": _mark, "POP": _pop_op, "POP_MARK": _pop_mark_op,
    "NONE": _constant(None), "NEWTRUE": _constant(True), "NEWFALSE": _constant(False),
    "BININT": _push_arg, "BININT1": _push_arg, "BININT2": _push_arg, "LONG1": _push_arg,
    "BINFLOAT": _push_arg,
    "BINUNICODE": _push_arg, "SHORT_BINUNICODE": _push_arg, "BINUNICODE8": _push_arg,
    "BINBYTES": _push_arg, "SHORT_BINBYTES": _push_arg, "BINBYTES8": _push_arg, "BYTEARRAY8": _push_arg,
    "EMPTY_TUPLE": _constant(()), "TUPLE": lambda m, arg: m.push(tuple(m.pop_mark())),
    "TUPLE1": _tuple_n(1), "TUPLE2": _tuple_n(2), "TUPLE3": _tuple_n(3),
    "EMPTY_LIST": lambda m, arg: m.push([]), "LIST": lambda m, arg: m.push(m.pop_mark()),
    "APPEND": _append, "APPENDS": _appends,
    "EMPTY_DICT": lambda m, arg: m.push({}), "DICT": _dict, "SETITEM": _setitem, "SETITEMS": _setitems,
    "GLOBAL": _global_op, "STACK_GLOBAL": _stack_global, "REDUCE": _reduce, "BUILD": _build,
    "BINPUT": _memo_put, "LONG_BINPUT": _memo_put, "MEMOIZE": _memoize,
    "BINGET": _memo_get, "LONG_BINGET": _memo_get,
}


# ---------------------------------------------------------------------- numpy, rebuilt here
def _want(args: tuple, n: int | tuple[int, ...], func: _Global) -> None:
    counts = (n,) if isinstance(n, int) else n
    if len(args) not in counts:
        raise _Refused(f"{func.qualname} with {len(args)} arguments (numpy writes {n})")


def _new_array(m: _Machine, func: _Global, args: tuple) -> _ArrayStub:
    """``_reconstruct(ndarray, (0,), b'b')``: an empty array that BUILD fills."""
    _want(args, 3, func)
    cls, shape, typecode = args
    if not (isinstance(cls, _Global) and cls.kind == "ndarray"):
        raise _Refused(f"{func.qualname} of a {_what(cls)}, not numpy.ndarray")
    if type(shape) is not tuple or not isinstance(typecode, bytes | bytearray):
        raise _Refused(f"{func.qualname} with arguments unlike numpy's")
    return _ArrayStub()


def _new_dtype(m: _Machine, func: _Global, args: tuple) -> _DtypeStub:
    """``numpy.dtype(descr, align, copy)``; BUILD then gives its byte order."""
    _want(args, 3, func)
    descr, align, copy = args
    if type(descr) is not str or type(align) is not bool or type(copy) is not bool:
        raise _Refused("numpy.dtype with arguments unlike numpy's")
    if descr in OBJECT_DTYPES and not m.allow_object_wrapper:
        raise _Refused("an object-dtype array or scalar (only bool, int, uint and float dtypes)")
    if descr not in NUMERIC_DTYPES | OBJECT_DTYPES:
        raise _Refused(f"dtype {_text(descr)!r} (only bool, int, uint and float dtypes)")
    return _DtypeStub(descr)


def _dtype_from_state(descr: str, state: Any) -> np.dtype:
    """The dtype of ``descr`` in the byte order of numpy's dtype state
    ``(3, order, None, None, None, elsize, alignment, flags[, metadata])``."""
    if type(state) is not tuple or len(state) not in (8, 9) or not _is_int_in(state[0], (3, 4)):
        raise _Refused(f"a dtype state unlike numpy's for {descr!r}")
    order, sub, names, fields = state[1:5]
    if type(order) is not str or order not in ("<", ">", "|", "="):
        raise _Refused(f"a dtype state with byte order {_text(order)} for {descr!r}")
    if sub is not None or names is not None or fields is not None:
        raise _Refused(f"a structured or sub-array dtype state for {descr!r} (only plain numbers)")
    if len(state) == 9 and state[8] is not None:
        raise _Refused(f"dtype metadata for {descr!r}")
    if descr in OBJECT_DTYPES:
        return np.dtype(object)
    return np.dtype(order + descr if order in "<>" else descr)


def _plain_dtype(dtype: Any, what: str) -> np.dtype:
    if isinstance(dtype, _DtypeStub):
        raise _Refused(f"{what} with a dtype that was never built")
    if not isinstance(dtype, np.dtype):
        raise _Refused(f"{what} with a {_what(dtype)} as its dtype")
    if dtype.hasobject:
        raise _Refused(f"an object-dtype {what} (only np.save's 0-d wrapper of the whole value)")
    return dtype


def _checked_shape(shape: Any) -> tuple[int, ...]:
    """``shape`` if it is a tuple of at most MAX_DIMS ints >= 0 with at most MAX_ELEMENTS elements."""
    if type(shape) is not tuple or not all(type(d) is int for d in shape):
        raise _Refused(f"an array shape that is not a tuple of ints ({_text(shape)})")
    if len(shape) > MAX_DIMS:
        raise _Refused(f"an array of {len(shape)} dimensions (at most {MAX_DIMS})")
    if any(d < 0 for d in shape):
        raise _Refused(f"a negative array dimension in {_text(shape)}")
    if math.prod(shape) > MAX_ELEMENTS:
        raise _Refused(f"an array shape {_text(shape)} of more than {MAX_ELEMENTS:.0e} elements")
    return shape


def _array_from_bytes(data: Any, dtype: np.dtype, shape: tuple[int, ...], order: str,
                      axis_order: tuple[int, ...] | None = None) -> np.ndarray:
    """A fresh array of ``shape`` from exactly prod(shape) * itemsize bytes in ``order`` (laid out as
    numpy's own unpickling lays it out)."""
    if not isinstance(data, bytes | bytearray):
        raise _Refused(f"array data of type {_what(data)}, not bytes")
    need = math.prod(shape) * dtype.itemsize
    if len(data) != need:
        raise _Refused(f"an array of shape {_text(shape)} {dtype} declares {need} bytes but holds "
                       f"{len(data)}")
    if dtype.kind == "b" and bytes(data).translate(None, b"\x00\x01"):
        raise _Refused("a bool array with bytes other than 0 and 1")
    flat = np.frombuffer(bytearray(data), dtype=dtype)  # a fresh, writable copy of the bytes
    if axis_order is not None:
        return flat.reshape(shape, order="C").transpose(axis_order)
    return flat.reshape(shape, order=order)


def _object_wrapper(shape: tuple[int, ...], data: Any) -> _ObjectWrapper:
    """np.save's 0-d object array: numpy pickles its item as a one-item list."""
    if isinstance(data, bytes | bytearray):
        raise _Refused("an object-dtype array built from raw bytes (numpy would read them as pointers)")
    if type(data) is not list or shape != () or len(data) != 1:
        raise _Refused(f"an object-dtype array of shape {_text(shape)} (only np.save's 0-d wrapper)")
    return _ObjectWrapper(data[0])


def _array_from_state(state: Any, allow_object_wrapper: bool) -> np.ndarray | _ObjectWrapper:
    """numpy's ndarray state ``(1, shape, dtype, fortran, data)`` (or without the version)."""
    versioned = type(state) is tuple and len(state) == 5 and _is_int_in(state[0], (1,))
    if not (versioned or (type(state) is tuple and len(state) == 4)):
        raise _Refused("an array state unlike numpy's (version, shape, dtype, fortran, data)")
    shape, dtype, fortran, data = state[-4:]
    shape = _checked_shape(shape)
    if type(fortran) is not bool:
        raise _Refused("an array state whose fortran flag is not a bool")
    if allow_object_wrapper and isinstance(dtype, np.dtype) and dtype.hasobject:
        return _object_wrapper(shape, data)
    dtype = _plain_dtype(dtype, "array")
    array = _array_from_bytes(data, dtype, shape, "F" if fortran else "C")
    return array if dtype.isnative else array.astype(dtype.newbyteorder("="))  # as numpy's setstate


def _frombuffer(m: _Machine, func: _Global, args: tuple) -> np.ndarray:
    """Protocol 5's ``_frombuffer(buffer, dtype, shape, order[, axis_order])``."""
    _want(args, (4, 5), func)
    data, dtype, shape, order = args[:4]
    axis_order = args[4] if len(args) == 5 else None
    dtype = _plain_dtype(dtype, "array")
    shape = _checked_shape(shape)
    if type(order) is not str or order not in ("C", "F", "K") or (order == "K") != (axis_order is not None):
        raise _Refused(f"{func.qualname} with order {_text(order)!r} (numpy writes C, F, or K with an "
                       "axis order)")
    if axis_order is not None and (type(axis_order) is not tuple
                                   or not all(type(a) is int for a in axis_order)
                                   or sorted(axis_order) != list(range(len(shape)))):
        raise _Refused(f"{func.qualname} with an axis order that is not a permutation of the axes")
    return _array_from_bytes(data, dtype, shape, order, axis_order)


def _scalar(m: _Machine, func: _Global, args: tuple) -> np.generic:
    """``multiarray.scalar(dtype, bytes)``: one numpy number."""
    _want(args, 2, func)
    dtype = _plain_dtype(args[0], "scalar")
    return _array_from_bytes(args[1], dtype, (), "C")[()]


def _latin1_bytes(m: _Machine, func: _Global, args: tuple) -> bytes:
    """Protocol 2's ``_codecs.encode(text, 'latin1')`` spelling of a bytes object."""
    if len(args) != 2 or type(args[0]) is not str or type(args[1]) is not str or args[1] != "latin1":
        raise _Refused(f"{func.qualname} with arguments other than (str, 'latin1')")
    try:
        return args[0].encode("latin-1")
    except UnicodeEncodeError:
        raise _Refused(f"{func.qualname} of text that is not latin-1") from None


def _empty_bytes(m: _Machine, func: _Global, args: tuple) -> bytes:
    if len(args) != 0:
        raise _Refused(f"{func.qualname} with arguments (only bytes() for b'')")
    return b""


def _not_callable(m: _Machine, func: _Global, args: tuple) -> Any:
    raise _Refused(f"REDUCE calls {func.qualname} directly (numpy never does)")


_CONSTRUCTORS: dict[str, Callable[[_Machine, _Global, tuple], Any]] = {
    "reconstruct": _new_array, "dtype": _new_dtype, "frombuffer": _frombuffer, "scalar": _scalar,
    "latin1_bytes": _latin1_bytes, "empty_bytes": _empty_bytes, "ndarray": _not_callable,
}


# ---------------------------------------------------------------------- the result
_LEAVES = (type(None), bool, int, float, str)


def _check_plain(value: Any, depth: int, budget: list[int]) -> None:
    """Refuse ``value`` unless it is plain data no deeper than MAX_DEPTH and of at most MAX_ITEMS."""
    budget[0] -= 1
    if budget[0] < 0:
        raise _Refused(f"more than {MAX_ITEMS} values")
    if depth > MAX_DEPTH:
        raise _Refused(f"nesting deeper than {MAX_DEPTH} levels (or a cycle)")
    if type(value) in _LEAVES or isinstance(value, np.ndarray | np.generic):
        return  # numpy values exist only as built (and checked) here
    if type(value) is dict:
        for item in value.values():
            _check_plain(item, depth + 1, budget)
    elif type(value) in (list, tuple):
        for item in value:
            _check_plain(item, depth + 1, budget)
    elif isinstance(value, _ObjectWrapper):
        raise _Refused("an object-dtype array inside the value (only np.save's wrapper of the whole value)")
    elif isinstance(value, _STUBS):
        raise _Refused("a numpy array or dtype that was never built")
    elif isinstance(value, bytes | bytearray):
        raise _Refused("a bytes value (bytes are only allowed as array data)")
    else:
        raise _Refused(f"a {_what(value)} value")


def _parse(data: bytes, allow_object_wrapper: bool) -> Any:
    value = _Machine(allow_object_wrapper).run(bytes(data))
    if isinstance(value, _ObjectWrapper) and allow_object_wrapper:
        value = value.item
    _check_plain(value, 0, [MAX_ITEMS])
    return value


def _error(exc: _Refused, source: str, fix: str) -> ReferenceFormatError:
    what = "is a corrupt pickle" if exc.corrupt else "is not plain data"
    return ReferenceFormatError(f"{source} {what} ({exc.cause}); {fix}")


def parse_pickle(data: bytes, source: str = "the data", fix: str = DEFAULT_FIX) -> Any:
    """The plain value of pickle stream ``data``, rebuilt without running it (see the module doc).

    Returns dicts, lists, tuples, str, int, float, bool, None, numeric numpy arrays and scalars.
    Anything else raises a one-line ReferenceFormatError ``"<source> is not plain data (<cause>);
    <fix>"`` (or ``"... is a corrupt pickle ..."`` for a truncated or malformed stream).
    """
    try:
        return _parse(data, allow_object_wrapper=False)
    except _Refused as exc:
        raise _error(exc, source, fix) from None


def read_npy_data(raw: bytes, source: str = "the .npy data", fix: str = DEFAULT_FIX) -> Any:
    """The value of ``.npy`` bytes ``raw``: a numeric array (as :func:`read_npy_array`), or for an
    object array (``np.save`` of a dict, as TCDM's ``s_0``) the plain data of its pickle, parsed by
    :func:`parse_pickle`'s rules; a 0-d object array gives its item. One-line ReferenceFormatError
    (naming ``source``, the cause and ``fix``) for anything else."""
    f = io.BytesIO(raw)
    shape, fortran, dtype = _npy_header(f, source)
    if not dtype.hasobject:
        return _npy_numbers(f.read(), shape, fortran, dtype, source)
    try:
        return _parse(f.read(), allow_object_wrapper=True)
    except _Refused as exc:
        raise _error(exc, source, fix) from None


def read_npy_array(raw: bytes, source: str = "the .npy data") -> np.ndarray:
    """The numeric array of ``.npy`` bytes ``raw`` (no pickle: an object array is refused), read
    like ``np.load(allow_pickle=False)`` but with the dtype in :data:`NUMERIC_DTYPES` and the byte
    count checked against the header's shape before anything is allocated."""
    f = io.BytesIO(raw)
    shape, fortran, dtype = _npy_header(f, source)
    if dtype.hasobject:
        raise ReferenceFormatError(f"{source} is an object array (a pickle), not numbers; re-export it "
                                   "with numeric arrays only")
    return _npy_numbers(f.read(), shape, fortran, dtype, source)


def _npy_header(f: io.BytesIO, source: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """(shape, fortran order, dtype) from a ``.npy`` magic and header (numpy's parser of the header's
    dict literal, at most 10 kB; no pickle)."""
    try:
        version = np.lib.format.read_magic(f)
        if version == (1, 0):
            return np.lib.format.read_array_header_1_0(f)
        if version == (2, 0):
            return np.lib.format.read_array_header_2_0(f)
        raise ValueError(f"unsupported .npy version {version}")
    except Exception as exc:  # ValueError, SyntaxError, tokenize.TokenError, TypeError: a bad header
        raise ReferenceFormatError(f"{source} is not a readable .npy array ({_text(str(exc), 100)}); "
                                   "re-download the file") from None


def _npy_numbers(data: bytes, shape: tuple[int, ...], fortran: bool, dtype: np.dtype,
                 source: str) -> np.ndarray:
    """The array a ``.npy`` header describes, from exactly the bytes it needs (byte order kept)."""
    try:
        if dtype.fields is not None or dtype.subdtype is not None or \
                f"{dtype.kind}{dtype.itemsize}" not in NUMERIC_DTYPES:
            raise _Refused(f"dtype {_text(dtype.str)} (only bool, int, uint and float dtypes)")
        return _array_from_bytes(data, dtype, _checked_shape(shape), "F" if fortran else "C")
    except _Refused as exc:
        raise ReferenceFormatError(f"{source} is not a readable .npy array ({exc.cause}); "
                                   "re-download the file") from None

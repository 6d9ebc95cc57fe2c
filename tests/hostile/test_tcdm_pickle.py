"""Hostile TCDM ``s_0`` pickles: each is refused with a one-line ReferenceFormatError, never run,
never a crash; plain data written by CPython's pickler and numpy round-trips.

The hostile streams are assembled here opcode by opcode (``pickle``'s opcode constants); nothing in
this file unpickles anything.
"""

from __future__ import annotations

import ast
import io
import math
import pickle
import re
import struct
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import dexbench
from dexbench.errors import ReferenceFormatError
from dexbench.references.pickle_data import MAX_DEPTH, parse_pickle, read_npy_array, read_npy_data
from dexbench.references.tcdm import load_tcdm


# ---------------------------------------------------------------------- a tiny opcode assembler
def _global(module: str, name: str) -> bytes:
    return pickle.GLOBAL + f"{module}\n{name}\n".encode()


def _str(text: str) -> bytes:
    raw = text.encode()
    return pickle.BINUNICODE + struct.pack("<I", len(raw)) + raw


def _bytes(raw: bytes) -> bytes:
    return pickle.BINBYTES + struct.pack("<I", len(raw)) + raw


def _int(n: int) -> bytes:
    if -(2**31) <= n < 2**31:
        return pickle.BININT + struct.pack("<i", n)
    raw = n.to_bytes((n.bit_length() + 8) // 8, "little", signed=True)
    return pickle.LONG1 + bytes([len(raw)]) + raw


def _tuple(*items: bytes) -> bytes:
    return pickle.MARK + b"".join(items) + pickle.TUPLE


def _stream(*ops: bytes, protocol: int = 3) -> bytes:
    return pickle.PROTO + bytes([protocol]) + b"".join(ops) + pickle.STOP


def _dtype(descr: str, order: str = "<", flags: int = 0) -> bytes:
    """numpy's ``dtype(descr, False, True)`` + BUILD of its state, as numpy writes it."""
    state = _tuple(_int(3), _str(order), pickle.NONE * 3, _int(-1), _int(-1), _int(flags))
    return (_global("numpy", "dtype") + _str(descr) + pickle.NEWFALSE + pickle.NEWTRUE + pickle.TUPLE3
            + pickle.REDUCE + state + pickle.BUILD)


def _new_array() -> bytes:
    """numpy's ``_reconstruct(ndarray, (0,), b'b')``: an array still to be BUILD."""
    return (_global("numpy.core.multiarray", "_reconstruct") + _global("numpy", "ndarray")
            + _int(0) + pickle.TUPLE1 + _bytes(b"b") + pickle.TUPLE3 + pickle.REDUCE)


def _array(shape: tuple[int, ...], dtype: bytes, data: bytes, fortran: bool = False) -> bytes:
    """:func:`_new_array` + BUILD of ``(1, shape, dtype, fortran, data)``, as numpy writes it."""
    flag = pickle.NEWTRUE if fortran else pickle.NEWFALSE
    return _new_array() + _tuple(_int(1), _tuple(*map(_int, shape)), dtype, flag, data) + pickle.BUILD


def _npy(pickled: bytes) -> bytes:
    """A ``.npy`` file of a 0-d object array whose pickle is ``pickled`` (np.save's layout)."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "|O", "fortran_order": False, "shape": ()})
    return header.getvalue() + pickled


F8_12 = np.array([1.0, 2.0]).tobytes()
POINTER_ARRAY = _array((), _dtype("O8", "|", 1), _bytes(struct.pack("<Q", 0x4141414141414141)))
"""The probe's payload: an object array whose one "pointer" is raw bytes from the file. Its dtype
state keeps "has objects" but clears numpy's list-pickle flag (flags 1; numpy writes 63), so numpy's
own ``__setstate__`` takes the bytes: the old restricted unpickler crashed on it (rc 139 at
``.item()``)."""


def test_the_assembled_numpy_forms_parse() -> None:
    """Positive control: the hand-built forms parse, so each refusal below is for its own cause."""
    np.testing.assert_array_equal(parse_pickle(_stream(_array((2,), _dtype("f8"), _bytes(F8_12)))),
                                  [1.0, 2.0])
    fortran = parse_pickle(_stream(_array((2, 1), _dtype("f8"), _bytes(F8_12), fortran=True)))
    assert fortran.flags.f_contiguous and fortran.shape == (2, 1)
    wrapped = _stream(_array((), _dtype("O8", "|", 63), pickle.EMPTY_LIST + _str("x") + pickle.APPEND))
    assert read_npy_data(_npy(wrapped)) == "x"  # np.save's 0-d wrapper, unwrapped


# ---------------------------------------------------------------------- the hostile corpus
def _nested(depth: int) -> bytes:
    """``depth`` lists, each inside the one before."""
    return pickle.EMPTY_LIST * depth + pickle.APPEND * (depth - 1)


HOSTILE = {
    # the probe: only allowed globals, yet an object array from raw pointer bytes
    "object_array_from_raw_bytes": (_npy(_stream(POINTER_ARRAY)), r"object-dtype array built from raw bytes"),
    "object_array_from_raw_bytes_numpy_flags": (_npy(_stream(_array((), _dtype("O8", "|", 63), _bytes(
        b"A" * 8)))), r"object-dtype array built from raw bytes"),
    "object_array_from_raw_bytes_bare": (_stream(POINTER_ARRAY), r"object-dtype"),
    "os_system": (_stream(_global("os", "system") + _str("touch pwned") + pickle.TUPLE1 + pickle.REDUCE),
                  r"global os\.system"),
    "posix_system_stack_global": (
        _stream(pickle.SHORT_BINUNICODE + b"\x05posix" + pickle.SHORT_BINUNICODE + b"\x06system"
                + pickle.STACK_GLOBAL + _str("id") + pickle.TUPLE1 + pickle.REDUCE, protocol=4),
        r"global posix\.system"),
    "builtins_eval": (_stream(_global("builtins", "eval") + _str("1+1") + pickle.TUPLE1 + pickle.REDUCE),
                      r"global builtins\.eval"),
    "numpy_load": (_stream(_global("numpy", "load") + _str("/etc/passwd") + pickle.TUPLE1 + pickle.REDUCE),
                   r"global numpy\.load"),
    "reduce_of_ndarray": (_stream(_global("numpy", "ndarray") + _tuple(_int(3)) + pickle.REDUCE),
                          r"REDUCE calls numpy\.ndarray directly"),
    "reduce_of_a_list": (_stream(pickle.EMPTY_LIST + pickle.EMPTY_TUPLE + pickle.REDUCE),
                         r"REDUCE calls a list"),
    "inst": (b"(ios\nsystem\n.", r"opcode INST"),
    "obj": (_stream(pickle.MARK + _global("numpy", "ndarray") + pickle.OBJ), r"opcode OBJ"),
    "newobj": (_stream(_global("numpy", "ndarray") + pickle.EMPTY_TUPLE + pickle.NEWOBJ), r"opcode NEWOBJ"),
    "persid": (_stream(_str("x") + pickle.BINPERSID), r"persistent object"),
    "ext1": (_stream(pickle.EXT1 + b"\x01"), r"extension registry"),
    "out_of_band_buffer": (_stream(pickle.NEXT_BUFFER, protocol=5), r"out-of-band buffer"),
    "truncated": (_stream(_array((2,), _dtype("f8"), _bytes(F8_12)))[:-30], r"corrupt pickle \(truncated"),
    "no_stop": (_stream(_str("x"))[:-1], r"corrupt pickle \(truncated or malformed"),
    "bytes_after_stop": (_stream(_str("x")) + b"junk", r"corrupt pickle \(4 bytes after STOP"),
    "shape_product_overflows": (_stream(_array((2**32, 2**32), _dtype("f8"), _bytes(b""))),
                                r"more than 1e\+09 elements"),
    "shape_deeply_nested": (_stream(_new_array() + _tuple(_int(1), _nested(100_000), _dtype("f8"),
                                                         pickle.NEWFALSE, _bytes(b"")) + pickle.BUILD),
                            r"not a tuple of ints \(list\)"),
    "shape_negative": (_stream(_array((-1, 2), _dtype("f8"), _bytes(F8_12))), r"negative array dimension"),
    "shape_too_many_dims": (_stream(_array((1,) * 40, _dtype("f8"), _bytes(F8_12[:8]))), r"40 dimensions"),
    "dtype_object": (_stream(_array((1,), _dtype("O8", "|", 63), pickle.EMPTY_LIST + pickle.NONE
                                    + pickle.APPEND)), r"object-dtype"),
    "dtype_object_nested": (_npy(pickle.dumps(np.array({"x": np.array([1, "a"], dtype=object)}, dtype=object),
                                              protocol=3)), r"object-dtype array of shape \(2,\)"),
    "dtype_object_wrapper_nested": (_npy(_stream(pickle.EMPTY_DICT + _str("x") + _array(
        (), _dtype("O8", "|", 63), pickle.EMPTY_LIST + pickle.NONE + pickle.APPEND) + pickle.SETITEM)),
        r"object-dtype array inside the value"),
    "dtype_complex": (_stream(_array((1,), _dtype("c16"), _bytes(b"\0" * 16))), r"dtype 'c16'"),
    "dtype_structured": (_stream(_global("numpy", "dtype") + _str("f8") + pickle.NEWFALSE + pickle.NEWTRUE
                                 + pickle.TUPLE3 + pickle.REDUCE + _tuple(_int(3), _str("<"), pickle.NONE,
                                 pickle.EMPTY_TUPLE, pickle.EMPTY_DICT, _int(-1), _int(-1), _int(0))
                                 + pickle.BUILD), r"structured or sub-array dtype"),
    "huge_declared_length": (_stream(pickle.BINBYTES + struct.pack("<I", 2**31) + b"few bytes"),
                             r"corrupt pickle \(truncated"),
    "huge_declared_length_8": (_stream(pickle.BINBYTES8 + struct.pack("<Q", 2**62) + b"few", protocol=4),
                               r"corrupt pickle \(truncated"),
    "array_bytes_short": (_stream(_array((10**6,), _dtype("f8"), _bytes(F8_12))),
                          r"declares 8000000 bytes but holds 16"),
    "bool_not_0_or_1": (_stream(_array((2,), _dtype("b1", "|"), _bytes(b"\x01\x02"))), r"bool array"),
    "deep_nesting": (_stream(_nested(MAX_DEPTH + 50)), r"nesting deeper than 100 levels"),
    "cycle": (_stream(pickle.EMPTY_LIST + pickle.BINPUT + b"\x00" + pickle.BINGET + b"\x00" + pickle.APPEND),
              r"nesting deeper than 100 levels \(or a cycle\)"),
    "memo_unknown": (_stream(pickle.BINGET + b"\x07"), r"memo entry 7 read before it was stored"),
    "memo_unfinished_array": (_stream(pickle.EMPTY_LIST + _new_array() + pickle.BINPUT + b"\x09"
                                      + pickle.APPEND + pickle.BINGET + b"\x09" + pickle.APPEND),
                              r"memo entry 9 is a numpy object read before it was built"),
    "build_twice": (_stream(_array((2,), _dtype("f8"), _bytes(F8_12)) + _tuple(_int(1)) + pickle.BUILD),
                    r"BUILD of a ndarray"),
    "unbuilt_array": (_stream(_new_array()), r"a numpy array or dtype that was never built"),
    "int_dict_key": (_stream(pickle.EMPTY_DICT + _int(1) + _str("x") + pickle.SETITEM),
                     r"dict key of type int"),
    "set": (_stream(pickle.EMPTY_SET, protocol=4), r"sets are not plain data"),
    "bytes_value": (_stream(_bytes(b"raw")), r"a bytes value"),
    "latin1_other_codec": (_stream(_global("_codecs", "encode") + _str("x") + _str("utf8") + pickle.TUPLE2
                                   + pickle.REDUCE), r"other than \(str, 'latin1'\)"),
    "append_to_dict": (_stream(pickle.EMPTY_DICT + pickle.NONE + pickle.APPEND), r"APPEND onto a dict"),
    "stack_underflow": (_stream(pickle.APPEND), r"corrupt pickle \(stack underflow"),
    "unknown_protocol": (_stream(pickle.NONE, protocol=9), r"protocol 9"),
}


def _refusal(call: Any, *args: Any) -> str:
    with pytest.raises(ReferenceFormatError) as info:
        call(*args)
    message = str(info.value)
    assert "\n" not in message and len(message) < 400, message
    return message


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_hostile_pickle_is_refused(case: str) -> None:
    raw, cause = HOSTILE[case]
    source = "x.npz: s_0"
    if raw.startswith(b"\x93NUMPY"):
        message = _refusal(read_npy_data, raw, source, "the fix")
    else:
        message = _refusal(parse_pickle, raw, source, "the fix")
    assert message.startswith("x.npz: s_0 is ") and message.endswith("; the fix"), message
    assert re.search(cause, message), message


def test_the_pickle_module_payload_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``pickle.dumps`` of an object whose ``__reduce__`` is os.system: refused, and nothing ran."""
    monkeypatch.chdir(tmp_path)

    class Evil:
        def __reduce__(self):
            import os

            return (os.system, ("touch pwned",))

    for protocol in (2, 3, 4, 5):
        message = _refusal(parse_pickle, pickle.dumps(Evil(), protocol=protocol))
        assert "system" in message and "no other code" in message
    assert not (tmp_path / "pwned").exists()


def _npy_header(header: str) -> bytes:
    """A ``.npy`` 1.0 magic + ``header`` (padded as numpy pads it), no data."""
    text = header.encode("latin1")
    pad = (-(10 + len(text) + 1)) % 64
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text) + pad + 1) + text + b" " * pad + b"\n"


@pytest.mark.parametrize("raw, cause", [
    (_npy_header("{'descr': '<f8', 'fortran_order': False, 'shape': (1000000000000,), }") + F8_12,
     r"more than 1e\+09 elements"),
    (_npy_header("{'descr': '<f8', 'fortran_order': False, 'shape': (100000000,), }") + F8_12,
     r"declares 800000000 bytes but holds 16"),
    (_npy_header("{'descr': '<f8', 'fortran_order': False, 'shape': (-2,), }") + F8_12, r"negative"),
    (_npy_header("{'descr': '<U2', 'fortran_order': False, 'shape': (1,), }") + b"\0" * 8, r"dtype <U2"),
    (_npy_header("{'descr': '<f8', 'fortran_order': False, 'shape': ((((, }"), r"not a readable"),
    (b"\x93NUMPY\x09\x00", r"not a readable"),
])
def test_hostile_npy_headers_are_refused(raw: bytes, cause: str) -> None:
    """Numeric ``.npy`` members: the byte count is checked before anything is allocated."""
    for reader in (read_npy_array, read_npy_data):
        message = _refusal(reader, raw, "x.npz: object_translation")
        assert message.startswith("x.npz: object_translation is not a readable .npy array (")
        assert re.search(cause, message), message


def test_object_array_as_a_numeric_member_is_refused(tmp_path: Path) -> None:
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array([np.zeros(3)] * 2 + [None], dtype=object), allow_pickle=True)
    assert "is an object array (a pickle), not numbers" in _refusal(read_npy_array, buf.getvalue())
    path = _tcdm_file(tmp_path / "tcdm_grab" / "trajectories", _npy(_stream(_str("x"))),
                      object_translation=buf.getvalue())
    message = _refusal(load_tcdm, path, tmp_path)
    assert message.startswith(f"{path}: object_translation is an object array (a pickle)"), message


# ---------------------------------------------------------------------- round trips
def _s0_like() -> dict[str, Any]:
    """Shaped like TCDM's s_0 (see tests/test_tcdm.py), with more kinds of values."""
    pos = np.linspace(-0.2, 0.9, 36)
    return {
        "initialized": {"position": pos * 0.5, "velocity": np.zeros_like(pos)},
        "motion_planned": {"position": pos.copy(), "velocity": pos.copy(),
                           "actions": np.arange(40 * 30, dtype=np.float32).reshape(40, 30)},
        "learned": {"position": pos.astype(np.float32), "velocity": np.asfortranarray(np.eye(3)),
                    "mask": np.array([True, False]), "ids": np.arange(4, dtype=np.uint16)},
        "meta": {"length": 73, "fps": 25.0, "ok": True, "none": None, "name": "hammer_use1",
                 "scale": np.float32(1.5), "step": np.int64(7), "flag": np.bool_(True),
                 "range": (0, -1, 2**40), "list": [1.5, "x", [None]], "half": np.float16(0.5),
                 "empty": np.zeros((0, 3)), "scalar_array": np.array(2.0)},
    }


def _same(a: Any, b: Any) -> bool:
    """Equal values of the same types; arrays equal in dtype, shape and bytes (NaN included)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, np.generic):
        return a.dtype == b.dtype and a.tobytes() == b.tobytes()
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(map(_same, a, b))
    if isinstance(a, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


@pytest.mark.parametrize("protocol", [2, 3, 4, 5])
def test_s0_like_round_trips(protocol: int) -> None:
    value = _s0_like()
    assert _same(parse_pickle(pickle.dumps(value, protocol=protocol)), value)


def test_np_save_wrapper_round_trips() -> None:
    """What TCDM's files hold: ``np.save`` of the dict (a 0-d object array, pickle protocol 3)."""
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.array(_s0_like(), dtype=object), allow_pickle=True)
    assert _same(read_npy_data(buf.getvalue()), _s0_like())
    numeric = io.BytesIO()
    np.lib.format.write_array(numeric, np.arange(3.0), allow_pickle=False)
    np.testing.assert_array_equal(read_npy_data(numeric.getvalue()), np.arange(3.0))


# ---------------------------------------------------------------------- bounded fuzzing
_NUMERIC = ["b1", "i1", "i2", "i4", "i8", "u1", "u2", "u4", "u8", "f2", "f4", "f8"]
_FUZZ_BASES = [pickle.dumps({"a": {"p": np.arange(3.0), "q": np.ones((2, 2), np.float32)}, "n": 3,
                             "s": np.float32(2.0), "t": (None, True, "x"), "l": [1.5, -2]}, protocol=p)
               for p in (2, 3, 4, 5)]
_arrays = st.sampled_from(_NUMERIC).flatmap(lambda d: hnp.arrays(
    np.dtype(d), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=3)))
_scalars = st.sampled_from(_NUMERIC).flatmap(
    lambda d: hnp.from_dtype(np.dtype(d)).map(lambda v, d=d: np.dtype(d).type(v)))
_leaves = (st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8)
           | _arrays | _arrays.map(np.asfortranarray) | _scalars)
_plain = st.recursive(_leaves, lambda inner: st.lists(inner, max_size=4)
                      | st.lists(inner, max_size=3).map(tuple)
                      | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=12)
_FUZZ = settings(max_examples=200, deadline=None, database=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow])


@_FUZZ
@given(base=st.sampled_from(_FUZZ_BASES),
       edits=st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=6),
       cut=st.none() | st.integers(0, 10**6), wrap=st.booleans())
def test_mutated_pickles_only_ever_refuse(base: bytes, edits: list[tuple[int, int]], cut: int | None,
                                          wrap: bool) -> None:
    raw = bytearray(base)
    for pos, byte in edits:
        raw[pos % len(raw)] = byte
    data = bytes(raw[: cut % (len(raw) + 1)] if cut is not None else raw)
    try:
        read_npy_data(_npy(data)) if wrap else parse_pickle(data)
    except ReferenceFormatError as exc:
        assert "\n" not in str(exc)


@_FUZZ
@given(value=_plain, protocol=st.sampled_from([2, 3, 4, 5]))
def test_plain_data_round_trips(value: Any, protocol: int) -> None:
    assert _same(parse_pickle(pickle.dumps(value, protocol=protocol)), value)


# ---------------------------------------------------------------------- through the public loaders
def _tcdm_file(folder: Path, s0_npy: bytes, name: str = "box_lift.npz", **members: bytes) -> Path:
    """A TCDM-layout ``.npz`` (as tests/test_tcdm.py writes them) whose ``s_0`` member is ``s0_npy``
    (and ``members``, raw ``.npy`` bytes, replace those numeric members)."""
    T = 8
    arrays = {"object_translation": np.zeros((T, 3)), "object_orientation": np.tile([1.0, 0, 0, 0], (T, 1)),
              "length": np.array(T), "SIM_SUBSTEPS": np.array(10), "DATA_SUBSTEPS": np.array(1)}
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    with zipfile.ZipFile(path, "w") as zf:
        for key, value in arrays.items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, value, allow_pickle=False)
            zf.writestr(f"{key}.npy", members.get(key, buf.getvalue()))
        zf.writestr("s_0.npy", s0_npy)
    return path


def test_crafted_s0_through_load_tcdm(tmp_path: Path) -> None:
    """The probe's file: the loader gives the one-line error (it used to segfault at ``.item()``)."""
    path = _tcdm_file(tmp_path / "tcdm_grab" / "trajectories", _npy(_stream(POINTER_ARRAY)))
    message = _refusal(load_tcdm, path, tmp_path)
    assert message.startswith(f"{path}: s_0 is not plain data (an object-dtype array built from raw bytes")
    assert "re-export the trajectory with numeric arrays only" in message


def test_crafted_s0_through_data_import(tmp_path: Path) -> None:
    """``dexbench data import tcdm``: the crafted file is reported as failed, the run goes on."""
    from dexbench.references.importers import import_references

    folder = tmp_path / "tcdm_grab" / "trajectories"
    _tcdm_file(folder, _npy(_stream(POINTER_ARRAY)))
    written, failures = import_references("tcdm", tmp_path / "tcdm_grab", tmp_path / "out")
    assert written == [] and len(failures) == 1
    assert "object-dtype array built from raw bytes" in failures[0][1] and "\n" not in failures[0][1]


@pytest.mark.parametrize("top, kind", [([1, 2, 3], "list"), ("states", "str"), (None, "NoneType"),
                                       (np.arange(3.0), "ndarray")])
def test_non_dict_s0_is_refused(tmp_path: Path, top: Any, kind: str) -> None:
    buf = io.BytesIO()
    wrapped = np.empty((), dtype=object)
    wrapped[()] = top
    np.lib.format.write_array(buf, wrapped, allow_pickle=True)
    path = _tcdm_file(tmp_path / "tcdm_grab" / "trajectories", buf.getvalue())
    message = _refusal(load_tcdm, path, tmp_path)
    assert f"s_0 is a {kind}, not a dict of states" in message


# ---------------------------------------------------------------------- nowhere else either
PICKLE_MODULES = {"pickle", "_pickle", "cPickle", "cloudpickle", "dill", "joblib", "shelve", "marshal"}


def _offences(path: Path) -> list[str]:
    """Pickle-module imports, and np.load / read_array calls without ``allow_pickle=False``, in ``path``."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import | ast.ImportFrom):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            out += [f"{path}:{node.lineno} imports {n}" for n in names if n.split(".")[0] in PICKLE_MODULES]
        elif (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
              and node.func.attr in ("load", "read_array")
              and ast.unparse(node.func.value) in ("np", "numpy", "np.lib.format", "numpy.lib.format")):
            flag = {k.arg: k.value for k in node.keywords}.get("allow_pickle")
            if not (isinstance(flag, ast.Constant) and flag.value is False):
                out.append(f"{path}:{node.lineno} {ast.unparse(node.func)} without allow_pickle=False")
    return out


def test_no_dexbench_module_unpickles() -> None:
    """No unpickling at all: no module of the package imports a pickle module (``pickle_data`` uses
    ``pickletools``' opcode parser only), and every ``np.load`` / ``read_array`` passes
    ``allow_pickle=False`` explicitly."""
    offences = [o for path in sorted(Path(dexbench.__file__).parent.rglob("*.py")) for o in _offences(path)]
    assert not offences, "; ".join(offences)


def test_a_zip_bomb_member_is_refused_before_it_is_unpacked(tmp_path: Path, monkeypatch) -> None:
    """A member that would unpack beyond `MAX_MEMBER_BYTES` is refused from its declared size
    (here the cap is lowered to 1 KiB; a real member is far below the real 256 MiB)."""
    import dexbench.references.tcdm as tcdm

    monkeypatch.setattr(tcdm, "MAX_MEMBER_BYTES", 1024)
    buf = io.BytesIO()
    np.lib.format.write_array(buf, np.zeros(4096), allow_pickle=False)
    path = _tcdm_file(tmp_path / "tcdm_grab" / "trajectories", _npy(_stream(POINTER_ARRAY)),
                      object_translation=buf.getvalue())
    message = _refusal(load_tcdm, path, tmp_path)
    assert "would unpack to" in message and "re-download" in message

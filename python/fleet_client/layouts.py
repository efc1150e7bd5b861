"""The payload layouts the client reads, checked against the fleet's own.

The fleet's payloads are ``#[repr(C)]`` Rust structs in shared memory. The client does not
trust a copy of their layout: ``fleet schema --json`` prints every payload's type name, size,
alignment and field offsets read off the Rust types, and :func:`check` compares a ctypes
structure with that, field by field, before anything is read. A difference is a
:class:`LayoutMismatch` that names the payload and the field, never garbage read from the wrong
offset. :func:`build` makes a ctypes structure straight from the schema, for payloads the
client has no class for.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import shutil
import subprocess
from pathlib import Path
from typing import Any, Dict, Optional, Type, Union

__all__ = [
    "LayoutMismatch",
    "Schema",
    "RobotTruth",
    "TruthHeader",
    "Beacon",
    "check",
    "build",
    "load_schema",
    "find_fleet",
]


class LayoutMismatch(RuntimeError):
    """A ctypes layout disagrees with the fleet's schema (`payload`, `field` say where)."""

    def __init__(self, payload: str, field: Optional[str], message: str) -> None:
        self.payload = payload
        self.field = field
        where = f"{payload}.{field}" if field else payload
        super().__init__(f"layout of {where} disagrees with `fleet schema --json`: {message}")


_SCALARS = {
    "u8": ctypes.c_uint8,
    "u16": ctypes.c_uint16,
    "u32": ctypes.c_uint32,
    "u64": ctypes.c_uint64,
    "i8": ctypes.c_int8,
    "i16": ctypes.c_int16,
    "i32": ctypes.c_int32,
    "i64": ctypes.c_int64,
    "f32": ctypes.c_float,
    "f64": ctypes.c_double,
}
_ARRAY = re.compile(r"^\[(.*); (\d+)\]$")


def ctype_of(ty: str) -> Any:
    """The ctypes type of a Rust field type as the schema spells it (`u64`, `[[f64; 3]; 8]`)."""
    ty = ty.strip()
    if ty in _SCALARS:
        return _SCALARS[ty]
    m = _ARRAY.match(ty)
    if m:
        return ctype_of(m.group(1)) * int(m.group(2))
    raise ValueError(f"no ctypes type for the Rust type {ty!r}")


def rust_type_of(ct: Any) -> str:
    """The Rust spelling of a ctypes field type, the inverse of :func:`ctype_of`."""
    if hasattr(ct, "_length_") and hasattr(ct, "_type_"):
        return f"[{rust_type_of(ct._type_)}; {ct._length_}]"
    code = getattr(ct, "_type_", None)
    bits = 8 * ctypes.sizeof(ct)
    if isinstance(code, str) and len(code) == 1 and code in "BHILQ":
        return f"u{bits}"
    if isinstance(code, str) and len(code) == 1 and code in "bhilq":
        return f"i{bits}"
    if isinstance(code, str) and len(code) == 1 and code in "fd":
        return f"f{bits}"
    return getattr(ct, "__name__", str(ct))


class Schema:
    """The parsed output of ``fleet schema --json``."""

    def __init__(self, doc: Dict[str, Any]) -> None:
        self.doc = doc
        self.version: int = doc["schema_version"]
        self.max_robots: int = doc["max_robots"]
        self.prefix_pattern: str = doc.get("prefix", "fleet_<run>_")
        self.iceoryx2_root: str = doc.get("iceoryx2_root", "/tmp/iceoryx2/")
        self.flags: Dict[str, int] = doc.get("flags", {})
        self.payloads: Dict[str, Dict[str, Any]] = {p["type_name"]: p for p in doc["payloads"]}

    def payload(self, type_name: str) -> Dict[str, Any]:
        try:
            return self.payloads[type_name]
        except KeyError:
            raise LayoutMismatch(type_name, None, "the fleet has no payload of this name") from None

    def prefix(self, run_id: str) -> str:
        """The iceoryx2 prefix of run `run_id` (SPEC §2)."""
        return self.prefix_pattern.replace("<run>", run_id)

    def flag(self, name: str, default: int) -> int:
        return int(self.flags.get(name, default))


def check(cls: Type[ctypes.Structure], schema: Schema) -> None:
    """Refuses `cls` unless it has the fleet's layout of its payload, field by field.

    Compared: the type name (``cls.type_name()``), size, alignment, and for every field of the
    schema its name, offset, size and type; a field of `cls` the schema lacks is refused too.
    """
    name = cls.type_name()
    p = schema.payload(name)
    ours = {f[0]: (f[1], getattr(cls, f[0])) for f in cls._fields_}
    theirs = {f["name"]: f for f in p["fields"]}
    for fname, f in theirs.items():
        if fname not in ours:
            raise LayoutMismatch(name, fname, "the Python layout has no such field")
        ct, desc = ours[fname]
        if desc.offset != f["offset"]:
            raise LayoutMismatch(
                name, fname, f"offset {desc.offset} in Python, {f['offset']} in the fleet"
            )
        if desc.size != f["size"]:
            raise LayoutMismatch(
                name, fname, f"size {desc.size} in Python, {f['size']} in the fleet"
            )
        if rust_type_of(ct) != f["ty"]:
            raise LayoutMismatch(
                name, fname, f"type {rust_type_of(ct)} in Python, {f['ty']} in the fleet"
            )
    for fname in ours:
        if fname not in theirs:
            raise LayoutMismatch(name, fname, "the fleet's payload has no such field")
    if ctypes.sizeof(cls) != p["size"]:
        raise LayoutMismatch(name, None, f"size {ctypes.sizeof(cls)} in Python, {p['size']} in the fleet")
    if ctypes.alignment(cls) != p["align"]:
        raise LayoutMismatch(
            name, None, f"alignment {ctypes.alignment(cls)} in Python, {p['align']} in the fleet"
        )


def build(schema: Schema, type_name: str) -> Type[ctypes.Structure]:
    """A ctypes structure made from the schema's layout of `type_name` (checked, too)."""
    p = schema.payload(type_name)
    fields = sorted(p["fields"], key=lambda f: f["offset"])
    cls = type(
        type_name.split("::")[-1],
        (ctypes.Structure,),
        {
            "_fields_": [(f["name"], ctype_of(f["ty"])) for f in fields],
            "type_name": staticmethod(lambda: type_name),
        },
    )
    check(cls, schema)
    return cls


# The payloads the client reads, as the client's code expects them. They are checked against
# the running fleet's schema at attach time, never trusted on their own.


class RobotTruth(ctypes.Structure):
    """One robot's true state at a tick (`fleet::RobotTruth`)."""

    _fields_ = [
        ("pose", ctypes.c_double * 3),
        ("v", ctypes.c_double),
        ("omega", ctypes.c_double),
        ("light", ctypes.c_double),
        ("estimate", ctypes.c_double * 2),
        ("rejected", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "fleet::RobotTruth"


class TruthHeader(ctypes.Structure):
    """Header of the truth sample of a tick (`fleet::TruthHeader`)."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("robots", ctypes.c_uint32),
        ("tick", ctypes.c_uint64),
        ("sim_time_s", ctypes.c_double),
        ("stamp_ns", ctypes.c_uint64),
        ("min_pair_distance_m", ctypes.c_double),
        ("collisions", ctypes.c_uint32),
        ("obstacle_collisions", ctypes.c_uint32),
        ("deadline_misses", ctypes.c_uint64),
        ("world_rejected", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "fleet::TruthHeader"


class Beacon(ctypes.Structure):
    """What a robot tells its neighbours at a tick (`fleet::Beacon`)."""

    _fields_ = [
        ("version", ctypes.c_uint32),
        ("robot", ctypes.c_uint32),
        ("tick", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("seq", ctypes.c_uint64),
        ("pose", ctypes.c_double * 3),
        ("velocity", ctypes.c_double * 2),
        ("light", ctypes.c_double),
        ("estimate", ctypes.c_double * 2),
        ("flags", ctypes.c_uint32),
        ("echo_to", ctypes.c_uint32),
        ("echo_stamp_ns", ctypes.c_uint64),
        ("echo_hold_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "fleet::Beacon"


def find_fleet(fleet: Union[str, os.PathLike, None] = None) -> str:
    """The `fleet` binary: `fleet`, else $FLEET_BIN, else `fleet` on the PATH."""
    candidates = [fleet, os.environ.get("FLEET_BIN"), shutil.which("fleet")]
    for c in candidates:
        if c and Path(c).is_file():
            return str(c)
    raise FileNotFoundError(
        "cannot find the `fleet` binary to read its schema: pass fleet=PATH, set FLEET_BIN, "
        "or put it on the PATH (cargo build puts it in target/debug/fleet)"
    )


def load_schema(
    schema: Union[Schema, Dict[str, Any], str, os.PathLike, None] = None,
    fleet: Union[str, os.PathLike, None] = None,
) -> Schema:
    """The fleet's schema: given, read from a JSON file, or printed by ``fleet schema --json``."""
    if isinstance(schema, Schema):
        return schema
    if isinstance(schema, dict):
        return Schema(schema)
    if schema is not None:
        return Schema(json.loads(Path(schema).read_text()))
    out = subprocess.run(
        [find_fleet(fleet), "schema", "--json"], check=True, capture_output=True, text=True
    )
    return Schema(json.loads(out.stdout))

"""The decoder's fast path: each pydantic model's checks, compiled from its fields, run on the raw msgpack map.

``compile_model(cls, limits)`` reads a model's fields -- ints and floats with ge/gt/le/lt, strs with
max_length/min_length/pattern, bools, str Literals, nested models, optionals, dicts with max/min_length, the array
and image types of ``shared.arrays`` -- and its validators (one-argument field validators before/after and model
validators after, called as they are), and writes one straight-line Python function per model, as ``dataclasses``
writes ``__init__`` (``source(cls)`` shows it): fields read by subscript, a short vector's common wire form checked
inline, other arrays and images by their type's ``from_wire``, the instance set up as ``model_construct`` does. It
accepts only what ``model_validate`` of the revived map accepts and builds the same instance (``__dict__`` in field
order, the same fields set); on an error, or on any form it does not vouch for (an int sent for a float, an openpi
numpy scalar, a field given by its python name), it raises ``Bail`` and the codec runs the slow path, whose error
names the field. A model with a type, config or validator it does not know gets no fast path (``None``). Pydantic
stays the definition; this only reads it.
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from typing import Any, Callable, Literal

import annotated_types as at
import numpy as np
from pydantic import BaseModel, BeforeValidator, PlainSerializer, WithJsonSchema
from pydantic.fields import FieldInfo

from shared.arrays import SCAN_MAX, SUSPECT, ArraySpec
from shared.codec_wire import MAX_NDIM, Limits, revive_marker

_CONFIG_OK = {"extra": ("forbid",), "arbitrary_types_allowed": (True, False), "populate_by_name": (True, False),
              "frozen": (True, False)}
_CAUGHT = "(ValueError, AssertionError)"  # what pydantic turns into a validation error when a validator raises


class Bail(Exception):
    """The fast path does not vouch for this payload: the slow path decides (and names the field)."""


class Unsupported(Exception):
    """A model uses a type or validator the fast path does not know: it has none."""


def compile_model(cls: type[BaseModel], limits: Limits) -> Callable[[Any], BaseModel] | None:
    try:
        gen = _Gen(limits)
        entry = gen.model(cls)
    except Unsupported:
        return None
    exec(compile(gen.text(), f"<fast path of {cls.__name__}>", "exec"), gen.ns)  # noqa: S102 (our own source)
    fn = gen.ns[entry]
    fn.source, fn.model = gen.text(), cls
    return fn


def source(cls: type[BaseModel], limits: Limits | None = None) -> str:
    """The generated source of ``cls``'s fast path (for reading and debugging)."""
    gen = _Gen(limits or Limits())
    gen.model(cls)
    return gen.text()


class _Gen:
    def __init__(self, limits: Limits):
        self.limits, self.defs, self.models, self.count, self.bound = limits, [], {}, 0, {}
        self.ns: dict[str, Any] = {"Bail": Bail, "new": object.__new__, **{  # BaseModel's slots, as model_construct
            f"set_{slot}": BaseModel.__dict__[f"__{slot}__"].__set__  # sets them (the descriptors, not setattr)
            for slot in ("dict", "pydantic_fields_set", "pydantic_extra", "pydantic_private")}}

    def text(self) -> str:
        return "\n\n".join(self.defs) + "\n"

    def bind(self, prefix: str, obj: Any) -> str:
        name = self.bound.get(id(obj))
        if name is None:  # each object once (it stays referenced by ns, so its id is not reused)
            self.count += 1
            name = self.bound[id(obj)] = f"{prefix}_{self.count}"
            self.ns[name] = obj
        return name

    def model(self, cls: type[BaseModel]) -> str:
        if cls in self.models:
            return self.models[cls]
        cfg = {k: v for k, v in cls.model_config.items() if k != "title"}
        if "extra" not in cfg or any(k not in _CONFIG_OK or v not in _CONFIG_OK[k] for k, v in cfg.items()):
            raise Unsupported(f"{cls.__name__}: model_config {cfg}")
        if cls.__pydantic_post_init__ or cls.__private_attributes__ or cls.__pydantic_root_model__:
            raise Unsupported(f"{cls.__name__}: post-init, private attributes or root model")
        dec = cls.__pydantic_decorators__
        if dec.validators or dec.root_validators or dec.computed_fields:
            raise Unsupported(f"{cls.__name__}: v1 validators or computed fields")
        fname = self.models[cls] = f"check_{cls.__name__}_{len(self.models)}"
        befores, afters = _field_validators(cls)
        fields = cls.model_fields
        optional = any(not f.is_required() for f in fields.values())
        body = [*(["unset = ()"] if optional else [])]
        for i, (name, f) in enumerate(fields.items()):
            if f.validation_alias is not None and f.validation_alias != f.alias:
                raise Unsupported(f"{cls.__name__}.{name}: a validation alias other than the alias")
            where, key, x = f"{cls.__name__}.{name}", f.alias or name, f"f{i}"
            check = []
            if name in befores:
                check += ["try:", f"    if {self.bind('before', befores[name])}({x}) is not {x}:", "        raise Bail",
                          f"except {_CAUGHT}:", "    raise Bail from None"]
            check += self.check(f.annotation, f.metadata, x, x, where)
            if name in afters:
                check += ["try:", f"    {x} = {self.bind('after', afters[name])}({x})",
                          f"except {_CAUGHT}:", "    raise Bail from None"]
            if f.is_required():  # missing: a KeyError, caught below (Bail)
                if len(check) == 1 and check[0].startswith(f"{x} = check_") and check[0].endswith(f"({x})"):
                    body.append(check[0][:-len(x) - 1] + f"d[{key!r}])")  # a nested model: f0 = check_(d['header'])
                else:
                    body += [f"{x} = d[{key!r}]", *check]
                continue
            if f.default_factory_takes_validated_data:
                raise Unsupported(f"{where}: a default factory of the validated data")
            body += ["try:  # present, as it mostly is: no cost", f"    {x} = d[{key!r}]", "except KeyError:",
                     f"    {x} = {self.bind('default', f.get_default)}(call_default_factory=True)",
                     f"    unset += ({name!r},)", *(["else:", *_indent(check)] if check else [])]
        every, n = self.bind("fields", frozenset(fields)), len(fields)
        body += [f"if len(d) != {n}{' - len(unset)' if optional else ''}:",
                 "    raise Bail  # a key that is no field's wire name: extra, or a field by its python name"]
        memo = cls.model_config.get("frozen") and all(_hashable_scalar(f.annotation) for f in fields.values())
        if memo:  # immutable and made of exact-typed scalars: equal fields give an equal instance, shared
            memo = self.bind("memo", {})
            body += [f"key = ({''.join(f'f{i}, ' for i in range(n))}{'unset' if optional else ''})",
                     f"m = {memo}.get(key)", "if m is not None:", "    return m"]
        body += [f"m = new({self.bind('cls', cls)})",
                 "set_dict(m, {" + ", ".join(f"{k!r}: f{i}" for i, k in enumerate(fields)) + "})",
                 f"set_pydantic_fields_set(m, set({every}))" if not optional else
                 f"set_pydantic_fields_set(m, set({every}) if not unset else set({every}) - set(unset))",
                 "set_pydantic_extra(m, None)", "set_pydantic_private(m, None)"]
        for d in dec.model_validators.values():
            if d.info.mode != "after" or _arity(d.func) != 1:
                raise Unsupported(f"{cls.__name__}.{d.cls_var_name}: only one-argument mode='after' model validators")
            body += ["try:", f"    m = {self.bind('model_after', d.func)}(m)", f"except {_CAUGHT}:",
                     "    raise Bail from None"]
        if memo:
            body += [f"if len({memo}) >= 256:", f"    {memo}.clear()", f"{memo}[key] = m"]
        body.append("return m")
        body = ["if type(d) is not dict:", "    raise Bail", "try:", *_indent(body),
                "except KeyError:  # a required field is missing", "    raise Bail from None"]
        self.defs.append(f"def {fname}(d):\n" + "\n".join(_indent(body)))
        return fname

    def check(self, ann: Any, metadata: list, src: str, dst: str, where: str) -> list[str]:
        """Statements that check the wire value in ``src`` and leave the field's value in ``dst`` (or raise Bail)."""
        cons, pattern, before = _constraints(metadata, where)
        origin = typing.get_origin(ann)
        bail = ["    raise Bail", *([f"{dst} = {src}"] if dst != src else [])]
        if before is not None:
            if cons or pattern or ann not in (Any, np.ndarray):
                raise Unsupported(f"{where}: a before-validator on {ann}")
            return self.opaque(before, ann is np.ndarray, src, dst)
        if ann is int or ann is float:
            if set(cons) - {"ge", "gt", "le", "lt"}:
                raise Unsupported(f"{where}: constraints {cons}")
            if not all(type(b) is int or (ann is float and type(b) is float and b - b == 0) for b in cons.values()):
                raise Unsupported(f"{where}: bounds {cons}")
            ops = {"ge": ">=", "gt": ">", "le": "<=", "lt": "<"}  # "not v > b", as pydantic tests: NaN fails
            tests = "".join(f" or not {src} {ops[k]} {b!r}" for k, b in cons.items())
            return [f"if type({src}) is not {ann.__name__}{tests}:", *bail]
        if ann is str:
            if set(cons) - {"max_length", "min_length"}:
                raise Unsupported(f"{where}: constraints {cons}")
            tests = "".join(f" or len({src}) {op} {cons[k]!r}" for k, op in (("max_length", ">"), ("min_length", "<"))
                            if k in cons)
            lines = [f"if type({src}) is not str{tests}:", *bail]
            if pattern is not None:  # pydantic searches with Rust's regex ($ = the very end): a full match is as strict
                match, seen = self.bind("pattern", re.compile(pattern).fullmatch), self.bind("matched", set())
                lines[2:2] = [f"if {src} not in {seen}:  # ids repeat: each distinct one is matched once",
                              f"    if {match}({src}) is None:", "        raise Bail",
                              f"    if len({seen}) < 4096:", f"        {seen}.add({src})"]
            return lines
        if (cons or pattern) and (pattern or origin is not dict or set(cons) - {"max_length", "min_length"}):
            raise Unsupported(f"{where}: constraints {cons} {pattern or ''} on {ann}")
        if ann is bool:
            return [f"if type({src}) is not bool:", *bail]
        if origin is Literal:
            values = typing.get_args(ann)
            if not all(type(x) is str for x in values):
                raise Unsupported(f"{where}: a non-str Literal")
            return [f"if type({src}) is not str or {src} not in {self.bind('literal', frozenset(values))}:", *bail]
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            return [f"{dst} = {self.model(ann)}({src})"]
        if origin in (typing.Union, types.UnionType):
            args = typing.get_args(ann)
            if len(args) != 2 or type(None) not in args:
                raise Unsupported(f"{where}: unions other than X | None")
            inner = [a for a in args if a is not type(None)][0]
            if src == dst:
                return [f"if {src} is not None:", *_indent(self.sub(inner, src, dst, where) or ["pass"])]
            return [f"if {src} is None:", f"    {dst} = None", "else:", *_indent(self.sub(inner, src, dst, where))]
        if origin is dict:
            kt, vt = typing.get_args(ann)
            self.count += 1
            k, x, out = (f"{p}{self.count}" for p in ("k", "x", "out"))
            tests = "".join(f" or len({src}) {op} {cons[c]!r}" for c, op in (("max_length", ">"), ("min_length", "<"))
                            if c in cons)
            return [f"if type({src}) is not dict{tests}:", "    raise Bail", f"{out} = {{}}",
                    f"for {k}, {x} in {src}.items():", *_indent(self.sub(kt, k, k, f"{where} keys")),
                    *_indent(self.sub(vt, x, x, f"{where} values")), f"    {out}[{k}] = {x}", f"{dst} = {out}"]
        raise Unsupported(f"{where}: type {ann}")

    def sub(self, ann: Any, src: str, dst: str, where: str) -> list[str]:
        info = FieldInfo.from_annotation(ann)
        return self.check(info.annotation, info.metadata, src, dst, where)

    def opaque(self, func: Callable, is_array: bool, src: str, dst: str) -> list[str]:
        """A field typed by its before-validator (arrays, images): a wire map the validator's ``from_wire`` vouches
        for (an ndarray already in the field's dtype and shape, an image map) takes it; any other value is revived
        as the slow path revives it, then validated. A short vector's common form is checked inline."""
        revived = self.bind("revived", _revived(func, is_array, self.limits))
        if not hasattr(func, "from_wire") or isinstance(func, ArraySpec) and len(func.shape) > MAX_NDIM:
            return [f"{dst} = {revived}({src})"]
        self.count += 1
        got, fw = f"got{self.count}", self.bind("from_wire", func.from_wire)
        lines = [f"{got} = {fw}({src}, {self.limits.max_array_bytes}) if type({src}) is dict and "
                 f"{func.wire_marker!r} in {src} else None", f"{dst} = {revived}({src}) if {got} is None else {got}"]
        spec = func if isinstance(func, ArraySpec) else None
        if spec is None or not spec.fixed or len(spec.shape) != 1 or spec.shape[0] > SCAN_MAX:
            return lines
        n, size = spec.dtype.itemsize, spec.shape[0] * spec.dtype.itemsize
        if size > self.limits.max_array_bytes:
            return lines
        cond = (f"type({src}) is dict and {func.wire_marker!r} in {src} and type(data_ := {src}.get(b'data')) is "
                f"bytes and len(data_) == {size} and {src}.get(b'dtype') == {spec.dtype.str!r} and "
                f"(dims_ := {src}.get(b'shape')) == {list(spec.shape)!r} and type(dims_[0]) is int")
        if spec.finite:  # as from_wire tests it: see shared.arrays.SUSPECT
            cond += f" and 1 not in data_[{n - 1}::{n}].translate({self.bind('suspect', SUSPECT[n])})"
        view = f"{self.bind('frombuffer', np.frombuffer)}(data_, {self.bind('dtype', spec.dtype)})"
        return [f"if {cond}:", f"    {dst} = {view}", "else:", *_indent(lines)]


def _revived(func: Callable, is_array: bool, limits: Limits) -> Callable[[Any], Any]:
    def validate_revived(v: Any):
        if type(v) is list:
            raise Bail  # the slow path revives inside lists
        try:
            if type(v) is dict:
                revived = revive_marker(v, "?", limits)
                if revived is v:
                    raise Bail  # a plain map: the slow path revives inside it
                v = revived
            out = func(v)
        except (ValueError, AssertionError):
            raise Bail from None
        if is_array and not isinstance(out, np.ndarray):
            raise Bail
        return out

    return validate_revived


def _constraints(metadata: list, where: str) -> tuple[dict, str | None, Callable | None]:
    cons, pattern, before = {}, None, None
    for m in metadata:
        if isinstance(m, (at.Ge, at.Gt, at.Le, at.Lt, at.MaxLen, at.MinLen)):
            cons.update((f.name, getattr(m, f.name)) for f in dataclasses.fields(m))
        elif isinstance(m, BeforeValidator) and before is None:
            before = m.func
        elif isinstance(m, (PlainSerializer, WithJsonSchema)):
            pass  # serialisation and JSON schema only
        elif set(getattr(m, "__dict__", ())) == {"pattern"} and isinstance(m, at.BaseMetadata):  # Field(pattern=)
            pattern = m.pattern
        else:
            raise Unsupported(f"{where}: metadata {m!r}")
    return cons, pattern, before


def _field_validators(cls: type[BaseModel]) -> tuple[dict, dict]:
    befores, afters = {}, {}
    for d in cls.__pydantic_decorators__.field_validators.values():
        if d.info.mode not in ("before", "after") or _arity(d.func) != 1:
            raise Unsupported(f"{cls.__name__}.{d.cls_var_name}: only one-argument before/after field validators")
        for name in list(cls.model_fields) if "*" in d.info.fields else d.info.fields:
            target = befores if d.info.mode == "before" else afters
            if name in target:
                raise Unsupported(f"{cls.__name__}.{name}: more than one {d.info.mode}-validator")
            target[name] = d.func
    return befores, afters


def _hashable_scalar(ann: Any) -> bool:
    """Whether a field's values are str / int / bool / str Literals (or None): exact types, so equal means equal.
    Not floats: -0.0 == 0.0."""
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        return all(_hashable_scalar(a) for a in typing.get_args(ann))
    ann = FieldInfo.from_annotation(ann).annotation
    return ann in (str, int, bool, type(None)) or typing.get_origin(ann) is Literal


def _arity(func: Callable) -> int:
    return len(inspect.signature(func).parameters)


def _indent(lines: list[str]) -> list[str]:
    return ["    " + line for line in lines]

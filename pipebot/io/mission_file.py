"""Reading mission files: safe YAML with line/column marks, validation, located errors.

Every problem is reported at once as ``file:line:col: error: dotted.path: message (got value)``.
The YAML is composed with PyYAML's SafeLoader, whose node tree keeps a mark on every key and value;
pydantic's error locations and the planner's issue paths are mapped back onto those marks.
"""

from __future__ import annotations

import difflib
import re
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from pydantic import BaseModel, ValidationError

from pipebot.errors import Issue, MissionError, PlanningError
from pipebot.mission import Mission

Loc = tuple  # a path into the document: ("route", 2, "angle_deg")


@dataclass
class Marks:
    """Line/column (1-based) of every value and key in the document, by path."""

    values: dict[Loc, tuple[int, int]] = field(default_factory=dict)
    keys: dict[Loc, tuple[int, int]] = field(default_factory=dict)

    def at(self, loc: Loc, prefer_key: bool = False) -> tuple[int, int]:
        loc = tuple(loc)
        while True:
            if prefer_key and loc in self.keys:
                return self.keys[loc]
            if loc in self.values:
                return self.values[loc]
            if loc in self.keys:
                return self.keys[loc]
            if not loc:
                return (1, 1)
            loc = loc[:-1]


def format_path(loc: Loc) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += ("." if out else "") + str(part)
    return out


_PATH_RE = re.compile(r"([^.\[\]]+)|\[(\d+)\]")


def parse_path(path: str) -> Loc:
    return tuple(int(m.group(2)) if m.group(2) is not None else m.group(1) for m in _PATH_RE.finditer(path))


def _mark(node) -> tuple[int, int]:
    return (node.start_mark.line + 1, node.start_mark.column + 1)


def _to_python(node, loader, loc: Loc, marks: Marks, issues: list[Issue], file: str):
    """Plain Python data from a composed node, recording marks and duplicate keys."""
    marks.values[loc] = _mark(node)
    if isinstance(node, yaml.MappingNode):
        out = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                line, col = _mark(key_node)
                issues.append(Issue(format_path(loc), "mapping keys must be plain names", line, col, file))
                continue
            key = str(loader.construct_object(key_node))
            kloc = loc + (key,)
            if key in out:
                line, col = _mark(key_node)
                first = marks.keys[kloc][0]
                issues.append(Issue(format_path(kloc), f"duplicate key '{key}' (first given on line {first})",
                                    line, col, file))
                continue
            marks.keys[kloc] = _mark(key_node)
            out[key] = _to_python(value_node, loader, kloc, marks, issues, file)
        return out
    if isinstance(node, yaml.SequenceNode):
        return [_to_python(v, loader, loc + (i,), marks, issues, file) for i, v in enumerate(node.value)]
    return loader.construct_object(node, deep=True)


def parse_yaml(text: str, file: str) -> tuple[object, Marks]:
    """Safe-load YAML text into plain data with marks; syntax errors become a MissionError."""
    marks = Marks()
    issues: list[Issue] = []
    loader = yaml.SafeLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            raise MissionError([Issue("", "the file is empty; a mission needs at least schema_version, "
                                      "name and a route", 1, 1, file)])
        data = _to_python(node, loader, (), marks, issues, file)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line, col = (mark.line + 1, mark.column + 1) if mark else (0, 0)
        problem = exc.problem or str(exc)
        if exc.context:
            problem = f"{exc.context}, {problem}"
        raise MissionError([Issue("", f"invalid YAML: {problem}", line, col, file)]) from None
    except yaml.YAMLError as exc:
        raise MissionError([Issue("", f"invalid YAML: {exc}", 0, 0, file)]) from None
    finally:
        loader.dispose()
    if issues:
        raise MissionError(issues)
    return data, marks


# --------------------------------------------------------------------------------------------
# pydantic errors -> located issues


def _unwrap(annotation):
    """The model classes an annotation can hold (through Optional, list, Annotated, unions)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _unwrap(typing.get_args(annotation)[0])
    if origin in (typing.Union, types.UnionType):
        out = []
        for a in typing.get_args(annotation):
            out.extend(_unwrap(a))
        return out
    if origin in (list, tuple):
        out = []
        for a in typing.get_args(annotation):
            out.extend(_unwrap(a))
        return out
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return []


def _model_at(loc: Loc, data) -> type[BaseModel] | None:
    """The pydantic model class that validates the mapping at ``loc`` in ``data``."""
    model: type[BaseModel] | None = Mission
    node = data
    candidates: list[type[BaseModel]] = [Mission]
    for part in loc:
        if isinstance(part, int):
            node = node[part] if isinstance(node, list) and part < len(node) else None
            continue
        if model is None or part not in model.model_fields:
            return None
        candidates = _unwrap(model.model_fields[part].annotation)
        node = node.get(part) if isinstance(node, dict) else None
        model = _pick(candidates, node)
    return model


def _pick(candidates, node):
    if not candidates:
        return None
    if len(candidates) == 1:
        return candidates[0]
    tag = node.get("type") if isinstance(node, dict) else None
    for c in candidates:
        f = c.model_fields.get("type")
        if f is not None and tag in typing.get_args(f.annotation):
            return c
    return None


def _strip_tags(loc: Loc, data) -> Loc:
    """Remove pydantic's union-member entries (e.g. the 'bend' tag) from an error location."""
    out = []
    node = data
    for part in loc:
        if isinstance(part, int):
            out.append(part)
            node = node[part] if isinstance(node, list) and 0 <= part < len(node) else None
        elif isinstance(node, dict) and part in node:
            out.append(part)
            node = node[part]
        elif isinstance(node, dict) and (part == node.get("type") or "[" in str(part)):
            continue  # discriminator tag or a union member name
        elif isinstance(node, list) and "[" in str(part):
            continue
        else:
            out.append(part)
            node = None
    return tuple(out)


def _got(value) -> str:
    if isinstance(value, str):
        return f" (got '{value}')"
    if isinstance(value, dict):
        return " (got a mapping)"
    if isinstance(value, list):
        return " (got a list)"
    if value is None:
        return " (got nothing)"
    if isinstance(value, bool):
        return f" (got {str(value).lower()})"
    return f" (got {value})"


_SIMPLE = {
    "float_parsing": "must be a number",
    "float_type": "must be a number",
    "int_parsing": "must be a whole number",
    "int_type": "must be a whole number",
    "int_from_float": "must be a whole number",
    "string_type": "must be a string",
    "bool_parsing": "must be true or false",
    "bool_type": "must be true or false",
    "list_type": "must be a list",
    "tuple_type": "must be a list",
    "dict_type": "must be a mapping",
    "model_type": "must be a mapping",
    "model_attributes_type": "must be a mapping",
    "finite_number": "must be a finite number",
}


def _message(err: dict, loc: Loc, data) -> tuple[str, bool]:
    """Message for one pydantic error, and whether it points at the key (not the value)."""
    kind = err["type"]
    ctx = err.get("ctx") or {}
    value = err.get("input")
    if kind == "missing":
        return "missing required field", False
    if kind == "extra_forbidden":
        model = _model_at(loc[:-1], data)
        hint = ""
        if model is not None:
            close = difflib.get_close_matches(str(loc[-1]), list(model.model_fields), n=1, cutoff=0.6)
            if close:
                hint = f" (did you mean '{close[0]}'?)"
        return f"unknown field{hint}", True
    if kind in ("greater_than", "greater_than_equal", "less_than", "less_than_equal"):
        op = {"greater_than": ">", "greater_than_equal": ">=", "less_than": "<", "less_than_equal": "<="}[kind]
        bound = next(iter(ctx.values()))
        return f"must be {op} {bound:g}{_got(value)}" if isinstance(bound, float | int) else f"must be {op} {bound}{_got(value)}", False
    if kind == "literal_error":
        if loc == ("schema_version",):
            return f"unsupported schema_version{_got(value)}; this pipebot reads version 1", False
        return f"must be one of {ctx.get('expected')}{_got(value)}", False
    if kind == "enum":
        return f"must be one of {ctx.get('expected')}{_got(value)}", False
    if kind == "union_tag_invalid":
        tags = [t.strip(" '") for t in str(ctx.get("expected_tags", "")).split(",")]
        close = difflib.get_close_matches(str(ctx.get("tag")), tags, n=1)
        hint = f" (did you mean '{close[0]}'?)" if close else ""
        return f"unknown piece type '{ctx.get('tag')}'{hint}; expected one of {ctx.get('expected_tags')}", False
    if kind == "union_tag_not_found":
        return "missing 'type' (straight, bend, tee, cross, reducer or end)", False
    if kind in ("too_short", "too_long"):
        what = "at least" if kind == "too_short" else "at most"
        n = ctx.get("min_length", ctx.get("max_length"))
        unit = "item" if isinstance(value, list | tuple) else "character"
        return f"must have {what} {n} {unit}{'s' if n != 1 else ''}{_got(value) if not isinstance(value, list | tuple) else ''}", False
    if kind in _SIMPLE:
        return _SIMPLE[kind] + _got(value), False
    if kind == "value_error":
        msg = str(err.get("msg", "")).removeprefix("Value error, ")
        return msg, False
    msg = str(err.get("msg", kind))
    return msg[:1].lower() + msg[1:] + _got(value), False


def validation_issues(exc: ValidationError, data, marks: Marks, file: str) -> list[Issue]:
    issues = []
    seen = set()
    for err in exc.errors(include_url=False):
        loc = _strip_tags(tuple(err["loc"]), data)
        msg, at_key = _message(err, loc, data)
        line, col = marks.at(loc, prefer_key=at_key)
        key = (loc, msg)
        if key in seen:
            continue
        seen.add(key)
        issues.append(Issue(format_path(loc), msg, line, col, file))
    return issues


def locate(issues: list[Issue], marks: Marks, file: str) -> list[Issue]:
    """Give path-only issues (from the planner) the line and column of what they name."""
    out = []
    for i in issues:
        loc = parse_path(i.path) if i.path else ()
        line, col = marks.at(loc)
        out.append(Issue(i.path, i.message, line, col, file, i.severity))
    return out


@dataclass(frozen=True)
class LoadedMission:
    """A validated mission with the marks of its source, for locating later issues."""

    mission: Mission
    file: str
    marks: Marks
    text: str


def load_mission_text(text: str, file: str = "<mission>") -> LoadedMission:
    """Parse and validate mission YAML; raises :class:`MissionError` with every located issue."""
    data, marks = parse_yaml(text, file)
    if not isinstance(data, dict):
        raise MissionError([Issue("", f"a mission file must be a mapping of sections{_got(data)}", 1, 1, file)])
    try:
        mission = Mission.model_validate(data)
    except ValidationError as exc:
        raise MissionError(validation_issues(exc, data, marks, file)) from None
    return LoadedMission(mission, file, marks, text)


def load_mission(path: str | Path) -> LoadedMission:
    """Read and validate a mission file; unreadable files are a MissionError too."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MissionError([Issue("", "no such file", 0, 0, str(path))]) from None
    except IsADirectoryError:
        raise MissionError([Issue("", "is a directory, not a mission file", 0, 0, str(path))]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError([Issue("", f"cannot read the file: {exc}", 0, 0, str(path))]) from None
    return load_mission_text(text, str(path))


def plan_loaded(loaded: LoadedMission):
    """Plan a loaded mission; planning issues come back located in its file."""
    from pipebot.core.planning import plan_mission

    try:
        plan = plan_mission(loaded.mission)
    except PlanningError as exc:
        issues = exc.issues or [Issue("", str(exc))]
        raise MissionError(locate(issues, loaded.marks, loaded.file)) from None
    located_warnings = tuple(locate(list(plan.warnings), loaded.marks, loaded.file))
    return _replace_warnings(plan, located_warnings)


def _replace_warnings(plan, warnings):
    import dataclasses

    return dataclasses.replace(plan, warnings=warnings)

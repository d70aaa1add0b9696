"""MkDocs hook: fill `<!-- generated: NAME -->` markers with tables generated from the code.

Nothing of what this hook writes is typed by hand, so the site cannot drift from the code:

- `mission-schema`: every pydantic model of `missions.schema` reachable from `MissionFile`: its
  fields, their types, constraints and defaults (from the models), and the unit comments written
  beside the fields in the source (read with `inspect`/`tokenize`, since the schema keeps its units
  as comments).
- `segment-kinds`: the segment kinds of `missions.schema.SEGMENT_KINDS` with their fields.
- `topic-table`: `bridge.telemetry.topics.markdown_table()`, the one topic table.
- `topic-payloads`: the top-level fields of each project payload schema (`tiltrotor.*`).
- `cli-reference`: the `--help` of every `tiltrotor` sub-command, from `bridge.cli.build_parser()`.
- `controllers`: the controller registry (`controllers.registry`), name and description.
- `sitl-parameters`: the autopilot's parameter list (`bridge.sitl.params.autopilot_params`).

A marker that names no generator fails the build (a typo must not silently leave a hole).
Registered in `mkdocs.yml` under `hooks:`; runs with the project installed (`pip install -e ".[docs]"`).
"""

from __future__ import annotations

import argparse
import inspect
import io
import re
import tokenize
import types
import typing
from collections.abc import Callable

MARKER = re.compile(r"<!--\s*generated:\s*([a-z0-9-]+)\s*-->")


# ---------------------------------------------------------------------------------- mission schema
def _field_comments(cls) -> dict[str, str]:
    """Trailing `# ...` comments of the field lines in a class body, by field name."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return {}
    comments: dict[str, str] = {}
    line_field: dict[int, str] = {}
    for number, line in enumerate(source.splitlines(), start=1):
        match = re.match(r"^    (\w+)\s*:", line)
        if match:
            line_field[number] = match.group(1)
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT and tok.start[0] in line_field:
            comments[line_field[tok.start[0]]] = tok.string.lstrip("#").strip()
    return comments


def _rules(cls) -> list[str]:
    """The cross-field rules of a model's validators, read from their source (one-of calls, errors)."""
    try:
        source = inspect.getsource(cls)
    except (OSError, TypeError):
        return []
    rules = []
    for match in re.finditer(r"_one_of\(self, ([^)]*)\)", source):
        args = [a.strip() for a in match.group(1).split(",")]
        names = [a.strip("\"'") for a in args if not a.startswith("required")]
        optional = any(a.replace(" ", "") == "required=False" for a in args)
        fields = ", ".join(f"`{n}`" for n in names)
        rules.append(f"{'at most' if optional else 'exactly'} one of {fields}")
    module = inspect.getmodule(cls)
    for name in dict.fromkeys(re.findall(r"\b(_\w+)\(", source)):  # module helpers the validators call
        helper = getattr(module, name, None)
        if inspect.isfunction(helper) and name != "_one_of":
            source += inspect.getsource(helper)
    validated = re.search(r"@field_validator\(([^)]*)\)", source)
    subject = ", ".join(f"`{n.strip()}`" for n in validated.group(1).replace('"', "").split(",")) if validated else ""
    for match in re.finditer(r'raise ValueError\(\s*f?"([^"]*)"', source):
        text = re.sub(r"\s*\([^()]*\{[^}]*\}[^()]*\)", "", match.group(1))
        if "{" in text:
            continue
        if subject and text.split()[0] not in cls.model_fields:
            text = f"{subject} {text}"
        rules.append(text)
    return rules


def _constraints(metadata, base=None) -> list[str]:
    out = []
    for item in metadata:
        for attr, sign in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤")):
            value = getattr(item, attr, None)
            if value is not None:
                out.append(f"{sign} {value:g}")
        for attr, word in (("min_length", "at least"), ("max_length", "at most")):
            value = getattr(item, attr, None)
            if value is not None:
                out.append("not empty" if base is str and attr == "min_length" else f"{word} {value} items")
        nested = getattr(item, "metadata", None)
        if nested:
            out.extend(_constraints(nested, base))
    return out


def _is_model(tp) -> bool:
    from pydantic import BaseModel

    return isinstance(tp, type) and issubclass(tp, BaseModel)


def _type_text(tp, models: list) -> str:
    """A reader's spelling of a type annotation; models met on the way are appended to `models`."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin is typing.Annotated:
        base, *metadata = args
        text = _type_text(base, models)
        extra = _constraints(metadata, base)
        for m in metadata:
            tag = getattr(m, "discriminator", None)
            if isinstance(tag, str):
                extra.append(f"chosen by `{tag}`")
            elif tag is not None:
                extra.append("chosen by the keys given")
        if any(type(m).__name__ == "BeforeValidator" for m in metadata):
            extra.append("or just the `kind` as a string")
        return f"{text} ({', '.join(extra)})" if extra else text
    if origin in (typing.Union, types.UnionType):
        parts = [a for a in args if a is not type(None)]
        text = " or ".join(_type_text(a, models) for a in parts)
        return text
    if origin is typing.Literal:
        return " \\| ".join(f"`{a!r}`".replace("'", '"') for a in args)
    if origin is tuple:
        if len(set(map(repr, args))) == 1:
            return f"[{len(args)} × {_type_text(args[0], models)}]"
        return "[" + ", ".join(_type_text(a, models) for a in args) + "]"
    if origin is list:
        return f"list of {_type_text(args[0], models)}"
    if origin is dict:
        return "mapping"
    if _is_model(tp):
        if tp not in models:
            models.append(tp)
        return f"[{tp.__name__}](#{tp.__name__.lower()})"
    if tp is float:
        return "number"
    if tp is int:
        return "integer"
    if tp is bool:
        return "true/false"
    if tp is str:
        return "text"
    if tp is typing.Any:
        return "any value"
    return f"`{getattr(tp, '__name__', tp)}`"


def _default_text(field) -> str:
    if field.is_required():
        return "**required**"
    default = field.get_default(call_default_factory=True)
    if default is None:
        return "–"
    if _is_model(type(default)):
        values = default.model_dump(exclude_defaults=False)
        return "`{" + ", ".join(f"{k}: {_yaml(v)}" for k, v in values.items()) + "}`"
    return f"`{_yaml(default)}`"


def _yaml(value) -> str:
    """A value as it would be written in the YAML file."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return value
    if isinstance(value, tuple | list):
        return "[" + ", ".join(_yaml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k}: {_yaml(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _model_section(model, models: list) -> str:
    inherited = {"Model", "BaseModel"}
    doc = inspect.cleandoc(model.__dict__.get("__doc__") or "").strip()
    comments: dict[str, str] = {}
    for cls in reversed(model.__mro__):
        if cls.__name__ not in inherited and _is_model(cls):
            comments.update(_field_comments(cls))
    lines = [f"### {model.__name__} {{#{model.__name__.lower()}}}", ""]
    if doc:
        lines += [doc.replace("\n", " "), ""]
    rules = [r for cls in model.__mro__ if _is_model(cls) and cls.__name__ not in inherited for r in _rules(cls)]
    if rules:
        lines += ["Rules: " + "; ".join(dict.fromkeys(rules)) + ".", ""]
    lines += ["| field | type | default | note |", "|---|---|---|---|"]
    names = sorted(model.model_fields, key=lambda n: n != "kind")  # the tag first
    for name in names:
        field = model.model_fields[name]
        annotation = field.annotation
        if field.metadata:
            annotation = typing.Annotated[(annotation, *field.metadata)]
        text = _type_text(annotation, models)
        note = comments.get(name, "").replace("|", "\\|")
        lines.append(f"| `{name}` | {text} | {_default_text(field)} | {note} |")
    return "\n".join(lines)


def mission_schema() -> str:
    from missions import schema

    models = [schema.MissionFile]
    sections = []
    i = 0
    while i < len(models):  # breadth first: the order a reader meets them in a file
        sections.append(_model_section(models[i], models))
        i += 1
    return "\n\n".join(sections)


def segment_kinds() -> str:
    from missions import schema

    rows = ["| `kind` | fields (besides `start`, `yaw`) | section |", "|---|---|---|"]
    union = typing.get_args(schema.SegmentSpec)[0]
    for model in typing.get_args(union):
        kind = typing.get_args(model.model_fields["kind"].annotation)[0]
        fields = [f"`{n}`" for n in model.model_fields if n not in ("kind", "start", "yaw")]
        rows.append(f"| `{kind}` | {', '.join(fields)} | [{model.__name__}](schema.md#{model.__name__.lower()}) |")
    kinds = {typing.get_args(m.model_fields["kind"].annotation)[0] for m in typing.get_args(union)}
    if kinds != set(schema.SEGMENT_KINDS):
        raise ValueError(f"segment kinds of the union {sorted(kinds)} != SEGMENT_KINDS {schema.SEGMENT_KINDS}")
    return "\n".join(rows)


# ---------------------------------------------------------------------------------------- telemetry
def topic_table() -> str:
    from bridge.telemetry.topics import markdown_table

    return markdown_table()


def topic_payloads() -> str:
    from bridge.telemetry.topics import TOPICS, schema_json

    parts = []
    for schema in dict.fromkeys(t.schema for t in TOPICS):
        if not schema.startswith("tiltrotor."):
            continue
        data = schema_json(schema)
        keys = ", ".join(f"`{t.key}`" for t in TOPICS if t.schema == schema)
        rows = [f"#### `{schema}`", "", f"Topic: {keys}.", "", "| field | type | description |", "|---|---|---|"]
        required = set(data.get("required", ()))
        for name, prop in data.get("properties", {}).items():
            kind = prop.get("type", "object" if "properties" in prop else "")
            kind = " or ".join(kind) if isinstance(kind, list) else kind
            star = "" if name in required else " (optional)"
            desc = (prop.get("description") or prop.get("title") or "").replace("|", "\\|")
            rows.append(f"| `{name}` | {kind}{star} | {desc} |")
        parts.append("\n".join(rows))
    return "\n\n".join(parts)


# ------------------------------------------------------------------------------------- command line
def cli_reference() -> str:
    from bridge.cli import build_parser

    parser = build_parser()
    parts = ["```text", _plain_width(parser), "```"]
    for name, command, help_text in _subcommands(parser):
        parts += ["", f"## tiltrotor {name}", "", (help_text or "").capitalize() + ".", ""]
        parts += ["```text", _plain_width(command), "```"]
        for sub_name, sub, sub_help in _subcommands(command):
            parts += ["", f"### tiltrotor {name} {sub_name}", "", (sub_help or "").capitalize() + ".", ""]
            parts += ["```text", _plain_width(sub), "```"]
    return "\n".join(parts)


def _subcommands(parser: argparse.ArgumentParser):
    """(name, parser, one-line help) of each sub-command of `parser`, in registration order."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {choice.dest: choice.help for choice in action._choices_actions}
            for name, command in action.choices.items():
                yield name, command, helps.get(name)


def _plain_width(parser: argparse.ArgumentParser) -> str:
    formatter = parser.formatter_class
    parser.formatter_class = lambda prog: formatter(prog, width=100)
    try:
        return parser.format_help().rstrip()
    finally:
        parser.formatter_class = formatter


def controllers() -> str:
    from controllers.registry import REGISTRY

    rows = ["| `--controller` | what it is | avoids obstacles |", "|---|---|---|"]
    for info in REGISTRY.values():
        avoids = getattr(info, "avoids_obstacles", getattr(info, "obstacles", False))
        rows.append(f"| `{info.name}` | {info.description} | {'yes' if avoids else '–'} |")
    return "\n".join(rows)


def sitl_parameters() -> str:
    from bridge.sitl.geofence import GEOFENCE_PARAMS
    from bridge.sitl.params import INT32, autopilot_params
    from controllers.registry import controller_names
    from plant.vehicle import load_vehicle

    rows = ["| parameter | type | default | allowed | set | description |", "|---|---|---|---|---|---|"]
    for spec in autopilot_params(load_vehicle(), controller_names(), None) + GEOFENCE_PARAMS:
        kind = "INT32" if spec.param_type == INT32 else "REAL32"
        default = f"{int(spec.default)}" if spec.param_type == INT32 else f"{spec.default:g}"
        if spec.allowed is not None:
            allowed = ", ".join(map(str, spec.allowed))
        else:
            allowed = f"[{spec.minimum:g}, {spec.maximum:g}]"
        when = "disarmed only" if spec.apply.value == "disarmed" else "any time"
        rows.append(f"| `{spec.name}` | {kind} | {default} | {allowed} | {when} | {spec.description} |")
    return "\n".join(rows)


GENERATORS: dict[str, Callable[[], str]] = {
    "mission-schema": mission_schema,
    "segment-kinds": segment_kinds,
    "topic-table": topic_table,
    "topic-payloads": topic_payloads,
    "cli-reference": cli_reference,
    "controllers": controllers,
    "sitl-parameters": sitl_parameters,
}


def on_page_markdown(markdown: str, page, config, files) -> str:
    """Replace every marker of the page with its generated Markdown."""

    def fill(match: re.Match) -> str:
        name = match.group(1)
        if name not in GENERATORS:
            raise KeyError(f"{page.file.src_path}: no generator {name!r}; known: {', '.join(GENERATORS)}")
        return GENERATORS[name]()

    return MARKER.sub(fill, markdown)

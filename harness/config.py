"""Loading a scenario: a YAML file (with ``extends``) or a mapping, ``--set`` overrides, and
validation against the schema (schema.py) and the cross-key checks (checks.py). Every problem
becomes one ``UserError`` line naming the file, the dotted key and what is allowed.

The schema's classes and constants and the checks' functions are re-exported here, so that
``config.Scenario``, ``config.changed`` and ``config.resolve`` stay where callers find them.
"""
from __future__ import annotations

import re
from pathlib import Path

import yaml
from pydantic import BaseModel, ValidationError

from harness.checks import (changed, check_consistency, first_fix_outside, resolve, resolve_init,  # noqa: F401
                            sensor_log, CLEARANCE_M, GROUND_KINDS)
from harness.errors import ScenarioError, UserError
from harness.schema import *  # noqa: F401,F403  (the schema's classes and constants)
from harness.schema import (DEFAULT_SCENARIO, Altitude, Hold, RollDoublet, Scenario, STurns,  # noqa: F401
                            Turn)


# ---------------------------------------------------------------- loading
def _set_dotted(raw, dotted, value, source):
    keys = dotted.split(".")
    node = raw
    for i, k in enumerate(keys):
        where = ".".join(keys[:i + 1])
        if isinstance(node, list):
            if not re.fullmatch(r"-?\d+", k):
                raise UserError(f"{source}: --set {dotted}: '{where}': {k!r} is not an index of the list "
                                f"{'.'.join(keys[:i])} (0 to {len(node) - 1})")
            j = int(k)
            if not -len(node) <= j < len(node):
                raise UserError(f"{source}: --set {dotted}: '{where}': no item {j} in {'.'.join(keys[:i])}, which has "
                                f"{len(node)}" + (f" (0 to {len(node) - 1})" if node else ""))
            k = j
        elif not isinstance(node, dict):
            raise UserError(f"{source}: --set {dotted}: '{'.'.join(keys[:i])}' is not a section")
        if i == len(keys) - 1:
            node[k] = value
            return
        nxt = node[k] if isinstance(node, list) else node.get(k)
        if nxt is None:
            nxt = {}
            node[k] = nxt
        node = nxt


def parse_overrides(pairs, source="command line"):
    """``["imu.grade=tactical", ...]`` -> list of (dotted key, YAML-parsed value)."""
    out = []
    for p in pairs or []:
        if "=" not in p:
            raise UserError(f"{source}: --set {p!r}: expected KEY=VALUE (e.g. imu.grade=tactical)")
        k, v = p.split("=", 1)
        try:
            out.append((k.strip(), yaml.safe_load(v)))
        except yaml.YAMLError as e:
            raise UserError(f"{source}: --set {k}: value is not YAML ({str(e).splitlines()[0]})") from None
    return out


def _close(word, choices):
    """The choice a mistyped word most likely meant: the same word in another case, else the
    nearest by difflib; None when nothing is near."""
    import difflib
    if not isinstance(word, str):
        return None
    lower = {c.lower(): c for c in choices}
    if word.lower() in lower:
        return lower[word.lower()]
    near = difflib.get_close_matches(word.lower(), list(lower), n=1, cutoff=0.6)
    return lower[near[0]] if near else None


def _format_error(label, err, model):
    """One line for pydantic's first error: where (``label(dotted key)``: the file or the
    --set), the key, what is wrong, and a "did you mean" where a key or a value is a near miss."""
    loc = ".".join(str(p) for p in err["loc"] if not str(p).startswith("function-"))
    t = err["type"]
    if t == "extra_forbidden":
        allowed = _allowed_keys(model, err["loc"][:-1])
        near = _close(str(err["loc"][-1]), allowed)
        hint = (f"; did you mean {near!r}?" if near else "") + (f"; allowed: {', '.join(allowed)}" if allowed else "")
        return f"{label(loc)}: {loc}: unknown key{hint}"
    msg = err["msg"]
    near = None
    if t == "union_tag_invalid":
        msg = msg.replace("Input tag", "manoeuvre type")
        near = _close(err.get("ctx", {}).get("tag"), re.findall(r"'([^']*)'", str(err.get("ctx", {}).get("expected_tags", ""))))
    elif t == "literal_error":
        near = _close(err.get("input"), re.findall(r"'([^']*)'", str(err.get("ctx", {}).get("expected", ""))))
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
    hint = f"; did you mean {near!r}?" if near is not None and near != err.get("input") else ""
    return f"{label(loc)}: {loc or '(top level)'}: {msg}{hint}"


def _allowed_keys(model, loc):
    m = model
    for p in loc:
        if isinstance(p, int):
            continue
        f = getattr(m, "model_fields", {}).get(p)
        if f is None:
            # a union member named by its tag
            for cls in (Hold, Turn, Altitude, STurns, RollDoublet):
                if p in cls.model_fields["type"].annotation.__args__:
                    m = cls
                    break
            continue
        ann = f.annotation
        for cand in _candidates(ann):
            if isinstance(cand, type) and issubclass(cand, BaseModel):
                m = cand
                break
    return list(getattr(m, "model_fields", {}).keys())


def _candidates(ann):
    args = getattr(ann, "__args__", None)
    if not args:
        return [ann]
    out = []
    for a in args:
        out.extend(_candidates(a))
    return out


def load_raw(path):
    """Read a scenario YAML file into a dict (UserError on a missing file or bad YAML)."""
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{path}: scenario file not found")
    try:
        raw = yaml.safe_load(p.read_bytes().decode("utf-8-sig"))
    except UnicodeDecodeError as e:
        raise UserError(f"{path}: not UTF-8 text (byte {e.start}); a scenario is a YAML text file") from None
    except OSError as e:
        raise UserError(f"{path}: cannot be read ({e.strerror or e})") from None
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        what = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise UserError(f"{path}: not valid YAML{at}: {what}") from None
    if raw is None:
        raise UserError(f"{path}: the scenario file is empty; a scenario is a mapping of keys (name, truth, imu, ...), "
                        "e.g. 'name: my-flight'")
    if not isinstance(raw, dict):
        raise UserError(f"{path}: a scenario is a mapping of keys (name, truth, imu, ...)")
    return raw


def _merge(base, over):
    """``over`` on top of ``base``: mappings merge key by key, anything else replaces."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _with_base(raw, path, seen=()):
    """Resolve ``extends: FILE`` (relative to the scenario file): the scenario is its base with
    its own keys on top; bases may extend bases."""
    if "extends" not in raw:
        return raw
    ref = raw.pop("extends")
    if not isinstance(ref, str):
        raise UserError(f"{path}: extends: must be a scenario file name")
    base_path = (Path(path).parent / ref).resolve()
    if not base_path.is_file():
        raise UserError(f"{path}: extends: file not found: {ref}")
    if base_path in seen:
        raise UserError(f"{path}: extends: {ref} extends itself (a cycle)")
    base = _with_base(load_raw(base_path), base_path, (*seen, base_path))
    return _merge(base, raw)


def scenario_path(word):
    """The scenario file a command-line word names: a file, else a shipped scenario by name
    (``circuit``, ``sky/banked-s-turns``: harness.shipped); UserError naming the closest
    shipped names when it is neither."""
    from harness import shipped
    p = Path(word)
    if p.is_file() or p.exists():
        return p
    found = shipped.find_scenario(str(word))
    if found is not None:
        return found
    close = shipped.names_like(str(word))
    hint = f"; did you mean {' or '.join(close)}?" if close else ""
    raise UserError(f"{word}: no such scenario file, nor a shipped scenario of that name{hint} "
                    "(harness scenarios lists them)")


class Origin:
    """Where a scenario's keys came from, so that a message names what the user wrote: the file
    and the ``--set`` that set a key, else the file; with the bundled default (which the user
    did not write, and whose keys give way to a --set that makes them inapplicable), the --set
    alone, or the default's own name."""

    def __init__(self, path, overrides, bundled):
        self.path, self.bundled = Path(path), bundled
        self.set = {k: v for k, v in overrides}

    def set_key(self, key):
        """The --set key that wrote ``key`` (itself, a section above it, or a key inside it), or None."""
        for k in self.set:
            if key == k or key.startswith(k + ".") or k.startswith(key + "."):
                return k
        return None

    def label(self, key):
        k = self.set_key(key) if key else None
        if k is not None:
            text = yaml.safe_dump(self.set[k], default_flow_style=True, width=10**6, sort_keys=False)
            text = text.strip().removesuffix("\n...")          # a scalar's document end marker
            # the user's file and the --set on it; with the bundled default, the --set alone
            return f"--set {k}={text}" if self.bundled else f"{self.path}: --set {k}={text}"
        if self.bundled:
            return f"the bundled default scenario ({self.path})"
        return str(self.path)


def gives_way(sc, key):
    """Whether ``key`` holds the bundled default's value, not one the user wrote (so that a run
    may adapt it to what the user's --set asks, as a script's own step rate)."""
    o = getattr(sc, "_origin", None)
    return isinstance(o, Origin) and o.bundled and o.set_key(key) is None


def where(sc, path, key):
    """The words naming what wrote ``key`` of a loaded scenario: its --set, or its file."""
    origin = getattr(sc, "_origin", None)
    return origin.label(key) if isinstance(origin, Origin) else str(path)


def load(path=None, overrides=(), duration_s=None, seed=None):
    """Load and validate a scenario (a file, or a shipped scenario's name); returns (Scenario,
    the scenario file's Path)."""
    path = scenario_path(path) if path is not None else DEFAULT_SCENARIO
    bundled = Path(path).resolve() == DEFAULT_SCENARIO.resolve()
    raw = _with_base(load_raw(path), path, (Path(path).resolve(),))
    return _validate(raw, path, overrides, duration_s, seed, bundled), path


def load_mapping(raw, overrides=(), duration_s=None, seed=None):
    """Validate a scenario given as a mapping (files in it are relative to the working
    directory); returns (Scenario, a stand-in path naming it in messages)."""
    import copy
    path = Path("<scenario>")
    if not isinstance(raw, dict):
        raise UserError(f"{path}: a scenario is a mapping of keys (name, truth, imu, ...)")
    raw = _with_base(copy.deepcopy(raw), path, ())
    return _validate(raw, path, overrides, duration_s, seed), path


def _pop_dotted(raw, key):
    """Remove a dotted key from a raw mapping; whether it was there."""
    *up, last = key.split(".")
    node = raw
    for k in up:
        node = node.get(k) if isinstance(node, dict) else None
    if isinstance(node, dict) and last in node:
        del node[last]
        return True
    return False


def _validate(raw, path, overrides, duration_s, seed, bundled=False):
    origin = Origin(path, overrides, bundled)
    for k, v in overrides:
        _set_dotted(raw, k, v, origin.label(""))
    if duration_s is not None:
        raw["duration_s"] = duration_s
    if seed is not None:
        raw["seed"] = seed
    gave_way = []
    while True:
        try:
            sc = Scenario.model_validate(raw)
        except ValidationError as e:
            raise UserError(_format_error(origin.label, e.errors()[0], Scenario)) from None
        try:
            check_consistency(sc, path)
        except ScenarioError as e:
            # a key of the bundled default that the user's --set made inapplicable gives way
            if bundled and origin.set_key(e.key) is None and len(gave_way) < 20 and _pop_dotted(raw, e.key):
                gave_way.append(e.key)
                continue
            raise UserError(f"{origin.label(e.key)}: {e.key}: {e.message}") from None
        sc._origin = origin
        return sc


def dump_resolved(sc):
    """The scenario as run, every default filled in, as YAML text."""
    return yaml.safe_dump(sc.model_dump(mode="json"), sort_keys=False)

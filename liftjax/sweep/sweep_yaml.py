"""Reading a sweep file's YAML: one top-level mapping, no key given twice, no alias bomb."""

from __future__ import annotations

import yaml

from liftjax.errors import UserError


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's safe loader, refusing a key given twice in one mapping (plain YAML keeps the last)."""

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.constructor.ConstructorError(None, None, f"key {key!r} given twice", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


MAX_VALUES = 1_000_000  # values a sweep file may hold with its YAML aliases expanded (an alias bomb: billions)


def _too_big(doc, limit: int) -> bool:
    """Whether `doc` holds more than `limit` values once every alias is expanded (a walk that stops there)."""
    stack, seen = [doc], 0
    while stack:
        node = stack.pop()
        seen += 1
        if seen > limit:
            return True
        if isinstance(node, dict):
            stack += list(node.keys()) + list(node.values())
        elif isinstance(node, list):
            stack += node
    return False


def read(text: str, source: str) -> dict:
    """The file's top-level mapping; UserError for invalid YAML, a nesting past Python's recursion
    limit, more than MAX_VALUES values with its aliases expanded, or another top level."""
    try:
        doc = yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.YAMLError as e:
        raise UserError(f"{source}: not valid YAML ({e})") from e
    except RecursionError:
        raise UserError(f"{source}: nested too deeply to be a sweep file") from None
    if _too_big(doc, MAX_VALUES):
        raise UserError(
            f"{source}: more than {MAX_VALUES:,} values once its YAML aliases (*name) are expanded: write them out"
        )
    if not isinstance(doc, dict):
        raise UserError(f"{source}: expected a mapping at the top level")
    return doc

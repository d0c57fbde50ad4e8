"""A shipped file trusted only together with its card: ``<file>.json`` beside it names the file's
sha256 (the INT8 models, the range prior)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path


def card_path_for(path: Path) -> Path:
    return Path(path).with_suffix(".json")


def read_card(path: Path, what: str, error: type[Exception]) -> object:
    """A JSON card's content; ``error`` naming the file where it is missing or not JSON (``what``
    names the card in that message, e.g. "depth refinement card")."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError as exc:
        raise error(f"{path}: missing") from exc
    except (OSError, ValueError) as exc:
        raise error(f"{path}: cannot read the {what} ({exc})") from exc


def sha256_of(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def card_mismatch(path: Path, data: bytes, card_sha256: object, card: str = "card") -> str | None:
    """Why ``data``, read from ``path``, is not the file its card describes; None when it is.
    ``card`` names the card in the message ("model card")."""
    digest = sha256_of(data)
    if digest == str(card_sha256).lower():
        return None
    return f"{path}: sha256 {digest} does not match its {card} {card_path_for(path).name} ({card_sha256})"

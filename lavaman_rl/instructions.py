"""Plain strings out of the values a TensorDict holds for text (instructions).

``td.get(keys.INSTRUCTION)`` returns a ``NonTensorData`` (one string, any batch size), a
``NonTensorStack`` (one string per batch element, possibly nested) or, for TensorDicts built by hand, a
``str`` or a list; ``str()`` of the tensordict types is their repr (``NonTensorData(data=...,
batch_size=...)``), which must never reach a log or a model. ``plain_texts`` flattens any of them to a
``list[str]`` (row-major over the batch), ``plain_text`` takes the one string of a 0-d or one-element
value::

    plain_text(td.get(keys.INSTRUCTION))      # "put the red block in the bowl"
    plain_texts(batch.get(keys.INSTRUCTION))  # ["put ...", "pack ...", ...], one per batch element
    instructions_of(batch)                    # the same, checked against the batch size (one string broadcast)
"""

from __future__ import annotations

from tensordict import NonTensorData, NonTensorStack, TensorDictBase

from lavaman_rl import keys

__all__ = ["plain_text", "plain_texts", "instructions_of"]


def plain_texts(value) -> list[str]:
    """Every string in ``value`` (``str``, ``NonTensorData``, ``NonTensorStack``, list or tuple, nested
    any depth) as a flat ``list[str]``; ``TypeError`` names the first element that is not text."""
    if isinstance(value, str):
        return [str(value)]
    if isinstance(value, NonTensorData):
        return plain_texts(value.data if value.batch_size == () else value.tolist())
    if isinstance(value, NonTensorStack):
        return plain_texts(value.tolist())
    if isinstance(value, (list, tuple)):
        return [s for v in value for s in plain_texts(v)]
    raise TypeError(f"expected text (str, NonTensorData, NonTensorStack or a list of str), got {type(value).__name__}: "
                    f"{value!r:.80}")


def plain_text(value) -> str:
    """The one string of a 0-d or one-element ``value`` (see :func:`plain_texts`); a ``NonTensorData``
    broadcast over a batch holds one string too. ``ValueError`` when it holds several different ones."""
    texts = plain_texts(value)
    if len(set(texts)) != 1:
        raise ValueError(f"expected one string, got {len(texts)}: {texts[:4]!r}")
    return texts[0]


def instructions_of(td: TensorDictBase) -> list[str]:
    """``td[INSTRUCTION]`` as a ``list[str]`` of the batch size ``B`` (``td [B]``; one string is
    broadcast to every element; an unbatched ``td`` gives its strings)."""
    if keys.INSTRUCTION not in td.keys():
        raise KeyError(f"input tensordict has no instruction key {keys.INSTRUCTION!r}")
    texts = plain_texts(td.get(keys.INSTRUCTION))
    b = td.batch_size[0] if td.batch_dims else len(texts)
    if len(texts) == 1 and b > 1:
        texts = texts * b
    if len(texts) != b:
        raise ValueError(f"{keys.INSTRUCTION!r} has {len(texts)} strings for batch size {b}")
    return texts

"""The codec's generated fast path: straight-line pack, decode and CRC functions,
generated once per message layout from the DBC's numbers.

:mod:`dbc.codec` holds the reference implementation (:class:`~dbc.codec.BitLayout`,
the checked pack walk, :func:`dbc.e2e.message_crc`): a loop over the signals,
readable, checked against cantools by the tests. A function here does the same
work for one layout unrolled, its constants inline, so it gives the same bytes,
the same numbers of the same types (tests compare them with the reference and
cantools for every message); the packer and parser take it by default
(``fast=True``), where it applies:

* :func:`decode_function`: payload -> physical values (``BitLayout.decode``);
* :func:`crc8_function`: CRC-8 SAE J1850 of a message's data ID and payload;
* :func:`pack_function`: values and the rolling counter -> payload, CRC included,
  a value out of range clipped and counted by the packer's own ``clip``; a
  missing signal is left to the reference walk, which names it.

Each function takes payloads of the message's length only (shorter raises
IndexError: the parser checks the DLC first). The source text is generated here
from the DBC's numbers (no outside input) and compiled once per distinct text.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any, cast

from dbc.e2e import CRC8_TABLE, CRC8_XOR_OUT

#: a signal's place in the payload as :class:`dbc.codec.BitLayout` gives it:
#: (name, start bit, mask, sign bit or 0, scale, offset)
Field = tuple[str, int, int, int, float, float]
#: a signal as the pack function takes it: (name, low, high, start bit, mask, scale, offset)
PackField = tuple[str, float, float, int, int, float, float]
Decoder = Callable[[bytes | bytearray], dict[str, float]]
Crc8 = Callable[[bytes | bytearray], int]
#: clip(message, signal, value, low, high) -> the value clipped (and counted), or raises
Clip = Callable[[str, str, float, float, float], float]
#: (values, counter, clip) -> payload
PackPayload = Callable[[Mapping[str, float], int, Clip], bytearray]


def _literal(value: object) -> str | None:
    """Source text that evaluates to exactly ``value`` (an int or a float), or None."""
    if type(value) is int or (type(value) is float and math.isfinite(value)):
        return repr(value)
    return None


_COMPILED: dict[str, Callable[..., Any]] = {}  # source -> function: each layout once


def _compile(
    source: str, name: str, constants: Mapping[str, object] | None = None
) -> Callable[..., Any]:
    function = _COMPILED.get(source)
    if function is None:
        namespace: dict[str, Any] = dict(constants or {})
        # the text is generated here from the DBC's numbers (no outside input)
        exec(compile(source, f"<dbc.codec_fast {name}>", "exec"), namespace)
        function = _COMPILED[source] = namespace[name]
    return function


def _raw_field(start: int, mask: int, sign_bit: int) -> str:
    """Source text of a little-endian field's raw value read from the payload's
    bytes ``d`` (small ints: cheaper than shifting one 64-bit int per field).

    Equal to ``(int.from_bytes(d, "little") >> start) & mask`` (sign extended with
    ``(raw ^ sign_bit) - sign_bit``, which equals ``raw - (mask + 1)`` when the sign
    bit is set) for ``d`` of the message's length.
    """
    length = mask.bit_length()
    first, shift = divmod(start, 8)
    last = (start + length - 1) // 8
    terms = [f"d[{first}]"] + [f"d[{i}] << {8 * (i - first)}" for i in range(first + 1, last + 1)]
    raw = " | ".join(terms)
    if shift:
        raw = f"({raw}) >> {shift}" if len(terms) > 1 else f"{raw} >> {shift}"
    if shift + length < 8 * len(terms):  # other fields share the top byte
        raw = f"({raw}) & {mask}"
    if sign_bit:
        raw = f"(({raw}) ^ {sign_bit}) - {sign_bit}"
    return raw


def _physical(raw: str, scale: float, offset: float) -> str | None:
    """Source text of ``raw * scale + offset`` with cantools' numbers, leaving out
    the operations that cannot change the value or its type (an int scale of 1, an
    int offset of 0 after a positive scale: no -0.0 to turn into 0.0)."""
    scale_text, offset_text = _literal(scale), _literal(offset)
    if scale_text is None or offset_text is None:
        return None
    text = f"({raw})"
    if not (type(scale) is int and scale == 1):
        text = f"{text} * {scale_text}"
    if not (type(offset) is int and offset == 0 and scale > 0):
        text = f"{text} + {offset_text}"
    return text


def decode_function(fields: tuple[Field, ...]) -> Decoder | None:
    """:meth:`dbc.codec.BitLayout.decode` of ``fields`` unrolled: one dict display,
    constants inline, the fields read from the bytes (data of the message's length
    only), so the values are the same numbers of the same types (tests compare with
    the reference and cantools); ``None`` if a scale or offset has no exact literal."""
    items = []
    for name, start, mask, sign_bit, scale, offset in fields:
        value = _physical(_raw_field(start, mask, sign_bit), scale, offset)
        if value is None:
            return None
        items.append(f"        {name!r}: {value},")
    source = "\n".join(["def decode(d):", "    return {", *items, "    }"])
    return cast(Decoder, _compile(source, "decode"))


def _crc8_expression(covered: Iterable[int], state: int) -> str:
    """Source text of CRC-8 SAE J1850 over the payload bytes ``d[i]`` for ``i`` in
    ``covered`` (in order), from the register ``state``, with the table as ``T``."""
    expression = str(state)
    for index in covered:
        expression = f"T[{expression} ^ d[{index}]]"
    return f"{expression} ^ {CRC8_XOR_OUT}"


def crc8_function(covered: Iterable[int], state: int) -> Crc8:
    """CRC-8 SAE J1850 over the payload bytes ``covered`` from the register ``state``
    (the data ID's), as one expression: what :func:`dbc.e2e.message_crc` computes,
    without its loop (tests compare the two)."""
    source = f"def crc8(d, T=_T):\n    return {_crc8_expression(covered, state)}"
    return cast(Crc8, _compile(source, "crc8", {"_T": CRC8_TABLE}))


def pack_function(
    name: str,
    fields: tuple[PackField, ...],
    base: int,
    length: int,
    counter_start: int | None,
    crc: tuple[int, tuple[int, ...], int] | None,
) -> PackPayload | None:
    """The checked pack walk of message ``name``, unrolled: the payload of the values
    and the rolling counter: ``base`` (padding and the constant bits), each value at
    its place, the counter's value at ``counter_start`` and, if ``crc`` = (CRC byte,
    covered bytes, data ID state) is given, the CRC. A value outside its range (or
    not finite) goes through ``clip(name, signal, value, low, high)`` in signal
    order, as in the reference walk (:meth:`dbc.codec.Packer.pack`), which returns
    it clipped (and counts it) or raises; a missing signal raises KeyError before
    anything else is done (the reference walk then names it). ``None`` instead of a
    function if a number has no exact literal."""
    reads, checks, clips, terms = [], [], [], [str(base)]
    for i, (signal, low, high, start, mask, scale, offset) in enumerate(fields):
        texts = [_literal(x) for x in (low, high, scale, offset)]
        if any(t is None for t in texts):
            return None
        low_t, high_t, scale_t, offset_t = texts
        reads.append(f"    v{i} = signals[{signal!r}]")
        checks.append(f"{low_t} <= v{i} <= {high_t}")
        clips += [
            f"        if not {low_t} <= v{i} <= {high_t}:",
            f"            v{i} = clip({name!r}, {signal!r}, v{i}, {low_t}, {high_t})",
        ]
        terms.append(f"((round((v{i} - {offset_t}) / {scale_t}) & {mask}) << {start})")
    if counter_start is not None:
        terms.append(f"(counter << {counter_start})")
    body = [f"    d = bytearray(({' | '.join(terms)}).to_bytes({length}, 'little'))"]
    if crc is not None:
        crc_byte, covered, state = crc
        body.append(f"    d[{crc_byte}] = {_crc8_expression(covered, state)}")
    in_range = [f"    if not ({' and '.join(checks)}):", *clips] if checks else []
    source = "\n".join(
        ["def pack(signals, counter, clip, T=_T):", *reads, *in_range, *body, "    return d"]
    )
    return cast(PackPayload, _compile(source, "pack", {"_T": CRC8_TABLE}))

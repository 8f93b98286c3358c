"""Where the networks run in bfloat16 and where in float32: decided by the hardware, not by the checkpoint.

bf16 autocast is only worth it where the device multiplies bf16 natively: a CUDA GPU that supports it without
emulation, or a CPU with AVX-512 BF16 or AMX tiles. Everywhere else (most laptop CPUs, ARM, Apple) PyTorch emulates
bf16, which makes the same work slower than in float32, so ``"auto"`` picks float32 there.

A precision is asked for in three ways, the first that is set wins:

1. explicitly: ``precision=`` in the API, ``--precision`` (or ``--set precision=``) on the command line;
2. the environment: ``ATLASNET_PRECISION=auto|fp32|bf16`` for a whole run;
3. the default: ``"auto"`` for a loaded network; for training, the config's ``precision`` (the ``laptop`` preset says
   ``"auto"``, ``paper`` and ``official`` say ``"fp32"``).

A checkpoint's recorded precision is what it was trained with (``an.describe`` shows it); it never decides where
the network runs afterwards. Forcing ``"bf16"`` on a device without native bf16 works, and warns once per process
that it will be slow. The output layer, the Chamfer loss and every metric stay float32 under bf16 autocast.

The same seed reproduces the same numbers on one machine *at one precision*: bf16 and float32 round differently.

    from atlasnet_lib.precision import resolve, autocast
    resolve()                    # "bf16" or "fp32": what "auto" (or $ATLASNET_PRECISION) gives on this CPU
    with autocast(None, "cpu"):  # None: the environment's, else auto
        ...
"""

from __future__ import annotations

import functools
import os
import warnings

import torch

from .checks import InputError

__all__ = [
    "PRECISIONS",
    "PRECISION_ENV",
    "native_bf16",
    "resolve",
    "requested",
    "autocast",
    "describe_precision",
    "explain",
]

PRECISIONS = ("auto", "fp32", "bf16")  # what may be asked for (float32 / bfloat16 are read as fp32 / bf16)
PRECISION_ENV = "ATLASNET_PRECISION"  # the environment variable that sets the precision of a whole run
_NAMES = {"fp32": "float32", "bf16": "bfloat16"}
_ALIASES = {name: short for short, name in _NAMES.items()}  # "float32" is read as "fp32", in any case


def native_bf16(device: torch.device | str = "cpu") -> bool:
    """Whether ``device`` multiplies bf16 natively: a CUDA GPU without emulation, or a CPU with AVX-512 BF16 or AMX
    tiles. False for every other device (ARM and Apple CPUs, MPS)."""
    device = torch.device(device)
    if device.type == "cuda":
        return torch.cuda.is_available() and torch.cuda.is_bf16_supported(including_emulation=False)
    if device.type == "cpu":
        return _cpu_bf16()
    return False


@functools.cache
def _cpu_bf16() -> bool:
    return bool(torch.cpu._is_avx512_bf16_supported() or torch.cpu._is_amx_tile_supported())


def _check(value: str, where: str) -> str:
    name = str(value).strip().lower()
    name = _ALIASES.get(name, name)
    if name not in PRECISIONS:
        raise InputError(f"{where}: unknown precision {value!r}; expected auto, fp32 (float32) or bf16 (bfloat16)")
    return name


def requested(precision: str | None = None, default: str = "auto") -> str:
    """The precision asked for, before the hardware is consulted: ``"auto"``, ``"fp32"`` or ``"bf16"``.

    ``precision`` when given, else ``$ATLASNET_PRECISION`` when set, else ``default``; ``"float32"`` and
    ``"bfloat16"`` are read as ``"fp32"`` and ``"bf16"``, in any case. Anything else is an ``InputError`` naming
    where it came from."""
    if precision is not None:
        return _check(precision, "precision")
    env = os.environ.get(PRECISION_ENV, "").strip()
    if env:
        return _check(env, f"${PRECISION_ENV}")
    return _check(default, "the default")


def resolve(precision: str | None = None, device: torch.device | str = "cpu", default: str = "auto") -> str:
    """The precision the networks run at on ``device``: ``"bf16"`` or ``"fp32"``.

    Args:
        precision: ``"auto"``, ``"fp32"``, ``"bf16"``, or None for ``$ATLASNET_PRECISION``, else ``default``.
        device: where the networks run; ``"auto"`` is bf16 only where :func:`native_bf16` says so.
        default: what None means when the environment variable is not set either.

    Returns:
        ``"bf16"`` or ``"fp32"``. An explicit ``"bf16"`` is kept on a device without native bf16 (it works,
        emulated), with a warning once per process and device type that it will be slow.
    """
    choice = requested(precision, default)
    native = native_bf16(device)
    if choice == "auto":
        return "bf16" if native else "fp32"
    if choice == "bf16" and not native:
        _warn_emulated(torch.device(device).type)
    return choice


@functools.cache
def _warn_emulated(device_type: str) -> None:  # cached: once per process and device type
    units = "AVX-512 BF16 or AMX" if device_type == "cpu" else "native bf16 support"
    warnings.warn(
        f"bf16 asked for on a {device_type.upper()} without {units}: PyTorch emulates it, several times "
        "slower than float32 (precision auto picks float32 here)",
        stacklevel=2,
    )


def autocast(precision: str | None, device: torch.device | str):
    """The networks' context manager: ``torch.autocast`` to bfloat16 on ``device``'s type where
    :func:`resolve` gives ``"bf16"`` for ``precision`` (None: the environment's, else auto), else a disabled
    autocast, a no-op."""
    device = torch.device(device)
    return torch.autocast(device.type, dtype=torch.bfloat16, enabled=resolve(precision, device) == "bf16")


def describe_precision(precision: str) -> str:
    """``"fp32"`` -> ``"float32"``, ``"bf16"`` -> ``"bfloat16"`` (``"auto"`` as is): for reports and notes."""
    return _NAMES.get(precision, precision)


def explain(device: torch.device | str = "cpu") -> str:
    """One line for a notebook's first cell: the precision the networks run at on ``device``, who asked for it,
    and what this device computes natively."""
    device = torch.device(device)
    asked = requested()
    used = describe_precision(resolve(asked, device))
    env = os.environ.get(PRECISION_ENV, "").strip()
    how = f"${PRECISION_ENV}={env}" if env else "auto: the default"
    if native_bf16(device):
        kind = "has native bf16 (AVX-512 BF16 or AMX)" if device.type == "cpu" else "computes bf16 natively"
    else:
        kind = "has no native bf16" if device.type == "cpu" else "does not compute bf16 natively"
    return f"networks run in {used} ({how}); this {device.type.upper()} {kind}"

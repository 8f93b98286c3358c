"""Orientation found, not asked: which of the 24 axis-aligned rotations puts a shape in the network's frame.

A network trained on upright shapes (+Y up, the objects' front towards -Z, the bodies' towards +Z:
``atlasnet_lib.inputs``) fits an input in another frame badly; ``inputs.frame_rotation(up, front)`` fixes that when
the user can name the file's axes. 3D-CODED (Groueix et al. ECCV 2018, section 3.3), the authors' follow-up, does
not ask: it searches the rotation itself, keeping the one whose reconstruction fits the input best. Here the
candidates are the 24 proper rotations that map axes to axes (files almost always differ from the training frame
by one of those: Z-up exporters, a model facing +X), and "fits best" is the Chamfer distance from the input to the
decoded surface (its regular template grid) after a short test-time refinement from each candidate's code. The
feed-forward codes of all 24 rotated copies, one encoder batch, prune the candidates first: a copy the network
cannot encode into anything close is not worth refining, and the few left share every refinement step
(``refine.refine_many``).

    found = search_orientation(model, points)        # points: [N, 3], unit ball, in the FILE's axes
    found.rotation                                   # R: canonical = R @ file point (as inputs.frame_rotation)
    found.up, found.front                            # e.g. "z", "-y": frame_rotation(found.up, found.front) == R

The search is chosen by the fit to the input alone (nothing else is known at test time). A shape symmetric under
some rotation fits equally well in several frames; the scores say so (``Orientation.scores``), and the choice
among equals is the first in ``ROTATIONS`` (smallest rotation first). Cost, measured by ``benchmarks/orientation.py``:
see ``benchmarks/orientation.json``.
"""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
import torch

from .inputs import AXES, NETWORK_FRONT, NETWORK_UP
from .models import evaluating
from .refine import RefineConfig, refine_many

__all__ = ["ROTATIONS", "Orientation", "search_orientation", "axis_name", "rotation_axes"]


def _proper_rotations() -> np.ndarray:
    """The 24 signed permutation matrices with determinant +1, identity first, then by rotation angle (trace
    1 + 2 cos(angle), largest first: quarter turns, third turns about diagonals, half turns), ties in a fixed order."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            R = np.zeros((3, 3))
            R[range(3), perm] = signs
            if np.linalg.det(R) > 0:
                out.append(R)
    out.sort(key=lambda R: (-np.trace(R), tuple(-R.ravel())))
    return np.stack(out)


ROTATIONS = _proper_rotations()  # [24, 3, 3]; ROTATIONS[0] is the identity
ROTATIONS.setflags(write=False)


def axis_name(vector) -> str:
    """The ``inputs.AXES`` name ("x", "-z", ...) of an axis-aligned unit vector."""
    v = tuple(int(round(float(c))) for c in np.asarray(vector).ravel())
    for name, axis in AXES.items():
        if axis == v:
            return name
    raise ValueError(f"axis_name: {list(np.ravel(vector))} is not an axis-aligned unit vector")


def rotation_axes(rotation, trained_on: str = "objects") -> tuple[str, str]:
    """(up, front): the file's axes that ``rotation`` (canonical = R @ file point) takes to the network's up (+Y)
    and front, named as ``inputs.frame_rotation`` reads them, so ``frame_rotation(up, front, trained_on)`` is R."""
    if trained_on not in NETWORK_FRONT:
        raise ValueError(f"trained_on must be one of {sorted(NETWORK_FRONT)}, got {trained_on!r}")
    R = np.asarray(rotation, np.float64)
    # R is orthogonal, so the file axis sent to the canonical axis a is R.T @ a
    up = R.T @ np.array(AXES[NETWORK_UP], float)
    front = R.T @ np.array(AXES[NETWORK_FRONT[trained_on]], float)
    return axis_name(up), axis_name(front)


@dataclass
class Orientation:
    """The rotation chosen by :func:`search_orientation` and what it was chosen from."""

    rotation: np.ndarray  # [3, 3] float64: canonical = rotation @ file point (the identity when nothing turns)
    up: str  # the file's axis that points up, in inputs.AXES names ("x", ..., "-z")
    front: str  # the file's axis the shape faces along
    index: int  # into ROTATIONS
    scores: np.ndarray  # [24] Chamfer to the input after the short refinement (inf: pruned before it)
    feed_forward: np.ndarray  # [24] Chamfer to the input of each candidate's feed-forward code
    seconds: float  # wall time of the whole search
    trained_on: str = "objects"

    @property
    def is_identity(self) -> bool:
        """True when the search kept the file's frame (``ROTATIONS[0]``, nothing turns)."""
        return self.index == 0


def search_orientation(
    model: torch.nn.Module,
    points,
    *,
    steps: int = 30,
    keep: int = 8,
    n_points: int = 1000,
    seed: int = 0,
    trained_on: str = "objects",
    progress: bool | None = None,
) -> Orientation:
    """The axis-aligned rotation that puts ``points`` in the frame ``model`` was trained in; an :class:`Orientation`.

    Every one of the 24 ``ROTATIONS`` is tried at once: the rotated copies are encoded in one batch, the ``keep``
    whose feed-forward codes fit best are refined together for ``steps`` steps (``refine_many``: one vmapped
    network call per step, on ``n_points`` of the input and ``n_points`` decoded points), and the candidate whose
    refined code fits its copy best wins. Rotating about the centroid keeps the unit-ball normalisation, so each
    copy is a valid encoder input. Only ``model.encode``, ``model.cfg`` and ``refine_many`` are used, so any
    network they accept works.

    Args:
        model: a trained point-cloud network.
        points: the input, a float array or tensor [N, 3] with N >= 3, normalised (unit ball, centroid at the
            origin) but in the file's axes; at most ``model.cfg.n_input_points`` of them are used.
        steps: refinement steps per kept candidate; 0 judges the feed-forward codes alone.
        keep: how many of the 24 candidates, best feed-forward fit first, are refined (1..24).
        n_points: input points each refinement step fits, and decoded points per step.
        seed: seeds every random draw: the same input and seed give the same result.
        trained_on: ``"objects"`` or ``"humans"``: which front the network expects (``inputs.NETWORK_FRONT``).
        progress: a tqdm bar over the refinement; None: only when run interactively.

    Returns:
        An :class:`Orientation`: ``rotation`` [3, 3] (canonical = rotation @ file point), the file's ``up`` and
        ``front`` axes, and the scores of every candidate (Chamfer to the input in the normalised frame; inf where
        pruned before refinement).
    """
    if trained_on not in NETWORK_FRONT:
        raise ValueError(f"trained_on must be one of {sorted(NETWORK_FRONT)}, got {trained_on!r}")
    if not 1 <= keep <= len(ROTATIONS):
        raise ValueError(f"search_orientation: keep must be in 1..{len(ROTATIONS)}, got {keep}")
    if steps < 0 or n_points < 1:
        raise ValueError(f"search_orientation: steps must be >= 0 and n_points >= 1, got {steps}, {n_points}")
    started = time.perf_counter()
    P = torch.as_tensor(np.asarray(points, np.float32))
    if P.dim() != 2 or P.shape[1] != 3 or len(P) < 3:
        raise ValueError(f"search_orientation: points must be [N, 3] with N >= 3, got {tuple(P.shape)}")
    gen = torch.Generator().manual_seed(seed)
    if len(P) > model.cfg.n_input_points:  # as many as the encoder takes: 24 copies of a dense scan would not pay
        P = P[torch.randperm(len(P), generator=gen)[: model.cfg.n_input_points]]
    copies = torch.einsum("rij,nj->rni", torch.from_numpy(ROTATIONS.astype(np.float32)), P)  # copy r: R_r @ points
    pick = torch.randperm(len(P), generator=gen)[:n_points]
    with evaluating(model):
        codes = model.encode(copies).float()  # on the model's device
        copies, pick = copies.to(codes.device), pick.to(codes.device)
        feed_forward = _fits(model, codes, copies, n_points, seed)
        # stable: among equal feed-forward fits the earlier (smaller) rotation is kept
        kept = np.argsort(feed_forward, kind="stable")[:keep]
        scores = np.full(len(ROTATIONS), np.inf)
        latents = codes[kept]
        if steps:
            # every candidate is refined on the same n_points of the input (rotated), with the same template draws
            refined = refine_many(
                model,
                copies[kept][:, pick],
                RefineConfig(steps=steps, n_points=n_points, seed=seed),
                latents=latents,
                progress=progress,
            )
            latents = torch.cat([r.latent for r in refined])
        # judged on every input point and the network's own output size, finer than the refinement's loss
        scores[kept] = _fits(model, latents, copies[kept], model.cfg.n_points, seed)
    best = int(np.argmin(scores))  # the first of equal minima: identity first
    rotation = ROTATIONS[best].copy()
    up, front = rotation_axes(rotation, trained_on)
    return Orientation(rotation, up, front, best, scores, feed_forward, time.perf_counter() - started, trained_on)


def _fits(model: torch.nn.Module, latents: torch.Tensor, targets: torch.Tensor, n_points: int, seed: int) -> np.ndarray:
    """Chamfer [S] from each code's surface, ``n_points`` decoded points, to its target [S, N, 3]: zero steps of
    ``refine_many``, so all S codes go through the network in one batched call (and the same template samples)."""
    start = refine_many(
        model, targets, RefineConfig(steps=0, n_points=n_points, seed=seed), latents=latents, progress=False
    )
    return np.array([r.losses[0] for r in start])

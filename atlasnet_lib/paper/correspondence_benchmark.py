"""The correspondence benchmark of notebook 05: correspondences through the atlas measured on bodies with
ground-truth correspondences (the anny bodies share one mesh topology), against the nearest-neighbour baseline.

    correspondence_benchmark   errors of each method on pairs of shapes with true correspondences
    human_benchmark            notebook 05's benchmark (its settings: BenchmarkSettings)
    benchmark_summary          what notebook 05 shows of it: tables, "% within r" curves, per-pair means

The operations it measures (the lookup, the transfers, the errors) are the library's:
:mod:`atlasnet_lib.correspondences`.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from tqdm.auto import tqdm

from ..correspondences import (
    correspondence_errors,
    decode_at,
    error_summary,
    fraction_within,
    nearest_atlas_coordinates,
    nearest_neighbour_correspondences,
    project_to_surface,
    random_pairs,
    shape_latents,
    template_vertex_predictions,
    vertex_areas,
)
from ..refine import RefineConfig, refine_many

__all__ = ["correspondence_benchmark", "BenchmarkSettings", "human_benchmark", "benchmark_summary", "CURVE_RADII_CM"]


def correspondence_benchmark(
    dataset,
    pairs,
    models: dict,
    n_atlas_points: int = 10_000,
    icp_points: int = 2000,
    seed: int = 0,
    progress: bool = True,
    refinements: dict | None = None,
) -> dict:
    """Correspondence errors on shapes with ground-truth correspondences (``dataset.correspondence_vertices``).

    For each pair (a, b) and each method, every vertex i of A is sent to a predicted position on B and compared
    with B's vertex i, in B's normalised units. Methods, for each named model:

    - ``"<name>"``: through the atlas (:func:`transfer_points` from A's true vertices, A and B encoded from the
      dataset's point clouds), the prediction lies on B's *generated* surface;
    - ``"<name> + snap"``: that prediction moved to the nearest point of B's *true* surface (the baseline's
      predictions lie there too, so the two are compared on equal terms);
    - ``"<name>, template vertices"``: only for a mesh template with the dataset's vertex count (see
      :func:`template_vertex_predictions`): B's vertex i predicted without A at all;

    and the baselines ``"NN, no alignment"`` and ``"NN after ICP"`` (:func:`nearest_neighbour_correspondences`).

    ``refinements``: {name: :class:`~atlasnet_lib.refine.RefineConfig`} -- that model's atlas of each body is
    refined to the body's point cloud first (3D-CODED's pipeline: template deformation, then regression), e.g.
    ``models={"ref": m, "ref, refined": m}, refinements={"ref, refined": RefineConfig(what="latent+decoder")}``.
    The refinement sees the same 2,500 points the encoder does, never the vertices it is measured on.

    Returns a dict:
      errors            {method: float32 [n_pairs, n_vertices]} in B's normalised units
      area_weights      [n_pairs, n_vertices] each vertex's area on B (:func:`vertex_areas`), for area-weighted
                        summaries
      scale             dataset units (metres for anny) per normalised unit of each pair's B [n_pairs]
      surface_distance  {name: float32 [n_bodies, n_vertices]}: each body's true vertices to its own generated
                        surface, the floor under the atlas's error before snapping
      pairs, bodies, body_scale   the pairs, the body indices used (in surface_distance's order), their scales
    """
    pairs = [(int(a), int(b)) for a, b in pairs]
    truth = _ground_truth(dataset, pairs)
    clouds = torch.stack([dataset[i]["points"] for i in truth.bodies])
    steps = tqdm(
        total=len(models) * (len(truth.bodies) + len(pairs)) + len(pairs), desc="correspondences", disable=not progress
    )
    refinements = refinements or {}
    unknown = sorted(set(refinements) - set(models))
    if unknown:
        raise ValueError(f"refinements for models not given: {unknown} (models: {sorted(models)})")
    errors, surface_distance = {}, {}
    for name, model in models.items():
        atlases = _body_atlases(model, truth.bodies, clouds, refinements.get(name), progress)
        found, surface_distance[name] = _atlas_errors(name, model, atlases, pairs, truth, n_atlas_points, steps)
        errors.update(found)
    errors.update(_baseline_errors(pairs, truth, icp_points, seed, steps))
    steps.close()
    return _benchmark_summary(dataset, pairs, truth, errors, surface_distance)


@dataclasses.dataclass
class _GroundTruth:
    """The bodies of a benchmark's pairs (sorted indices) with their true vertices (float64) and faces."""

    bodies: list[int]
    vertices: dict[int, np.ndarray]
    faces: dict[int, np.ndarray]


def _ground_truth(dataset, pairs) -> _GroundTruth:
    if not pairs:
        raise ValueError("no pairs to evaluate")
    if dataset.correspondence_vertices(0) is None:
        raise ValueError(f"{type(dataset).__name__} has no ground-truth correspondences")
    bodies = sorted({i for p in pairs for i in p})
    if bodies[0] < 0 or bodies[-1] >= len(dataset):
        raise ValueError(f"pair indices must be in [0, {len(dataset)}), got {bodies[0]}..{bodies[-1]}")
    vertices = {i: dataset.correspondence_vertices(i).astype(np.float64) for i in bodies}
    faces = {i: dataset.ground_truth_mesh(i)[1] for i in bodies}
    counts = {len(v) for v in vertices.values()}
    if len(counts) != 1:
        raise ValueError(f"shapes do not share one vertex count ({sorted(counts)}): no vertex-to-vertex truth")
    return _GroundTruth(bodies, vertices, faces)


def _body_atlases(model, bodies, clouds, refinement, progress: bool) -> dict:
    """{body: (network, latent)}: each body's atlas, encoded from its cloud, refined to it with a RefineConfig."""
    if refinement is None:
        return {i: (model, z) for i, z in zip(bodies, shape_latents(model, clouds))}
    if model.training:  # batch-norm in training mode would mix the bodies of a batch
        raise ValueError("model is in training mode; call model.eval() first (atlasnet_lib.load gives it in eval mode)")
    # every body at once: each refined as alone, the network calls shared (refine_many)
    refined = refine_many(model, clouds, refinement, progress=progress)
    return {i: (r.model, r.latent) for i, r in zip(bodies, refined)}


def _atlas_errors(name, model, atlases, pairs, truth: _GroundTruth, n_atlas_points, steps) -> tuple[dict, np.ndarray]:
    """One model's methods: {method: [errors of each pair]}, and each body's true vertices' distance to its atlas."""
    lookup, dist = {}, []  # A's true vertices -> (patch, coordinate) on A's atlas: depends on A only
    for i in truth.bodies:
        atlas, z = atlases[i]
        patch_ids, coords, sq = nearest_atlas_coordinates(atlas.generate_mesh(z, n_atlas_points), truth.vertices[i])
        lookup[i] = patch_ids, coords
        dist.append(np.sqrt(sq))
        steps.update()
    n_vertices = len(truth.vertices[truth.bodies[0]])
    direct = model.cfg.template == "mesh" and len(model.template_V) == n_vertices
    errors = {name: [], f"{name} + snap": []}
    if direct:
        errors[f"{name}, template vertices"] = []
    for a, b in pairs:
        pred = decode_at(*atlases[b], *lookup[a])
        V, F = truth.vertices[b], truth.faces[b]
        errors[name].append(correspondence_errors(pred, V))
        errors[f"{name} + snap"].append(correspondence_errors(project_to_surface(pred, V, F), V))
        if direct:
            errors[f"{name}, template vertices"].append(
                correspondence_errors(template_vertex_predictions(*atlases[b]), V)
            )
        steps.update()
    return errors, np.stack(dist).astype(np.float32)


def _baseline_errors(pairs, truth: _GroundTruth, icp_points: int, seed: int, steps) -> dict:
    """The nearest-neighbour baselines' {method: [errors of each pair]}, without and with ICP alignment."""
    errors = {"NN, no alignment": [], "NN after ICP": []}
    for k, (a, b) in enumerate(pairs):
        for label, align in (("NN, no alignment", "none"), ("NN after ICP", "similarity")):
            index, _ = nearest_neighbour_correspondences(
                truth.vertices[a], truth.vertices[b], align, icp_points, seed + k
            )
            errors[label].append(correspondence_errors(truth.vertices[b][index], truth.vertices[b]))
        steps.update()
    return errors


def _benchmark_summary(dataset, pairs, truth: _GroundTruth, errors: dict, surface_distance: dict) -> dict:
    """correspondence_benchmark's result (its docstring lists the fields)."""
    V, F = truth.vertices, truth.faces
    return {
        "errors": {k: np.stack(v).astype(np.float32) for k, v in errors.items()},
        "scale": np.array([dataset.normalization_of(b)[1] for _, b in pairs]),
        "pairs": pairs,
        "area_weights": np.stack([vertex_areas(V[b], F[b]) for _, b in pairs]).astype(np.float32),
        "surface_distance": surface_distance,
        "bodies": truth.bodies,
        "body_scale": np.array([dataset.normalization_of(i)[1] for i in truth.bodies]),
    }


# --------------------------------------------------------------------------------------------------------------
# Notebook 05's benchmark on the anny test bodies, and what it shows of it
# --------------------------------------------------------------------------------------------------------------

CURVE_RADII_CM = np.linspace(0, 40, 161)  # the radii of the "% within r" curves (cm)


@dataclasses.dataclass(frozen=True)
class BenchmarkSettings:
    """Notebook 05's benchmark: ``n_pairs`` random ordered pairs of test bodies (:func:`random_pairs`, ``seed``),
    atlases of ``n_atlas_points``, the ICP baseline on ``icp_points``, the refined model refined for
    ``refine_steps`` (code and decoder copy, :class:`~atlasnet_lib.refine.RefineConfig`)."""

    n_pairs: int = 100
    n_atlas_points: int = 10_000
    icp_points: int = 2000
    seed: int = 0
    refine_steps: int = 100  # most of the gain (benchmarks/refine.py humans runs 200), at the time a run can afford

    @classmethod
    def of(cls, quick: bool) -> BenchmarkSettings:
        """The full settings, or quick mode's (6 pairs, smaller atlases, 10 refinement steps)."""
        return cls(n_pairs=6, n_atlas_points=2500, refine_steps=10) if quick else cls()


def human_benchmark(
    bodies,
    models: dict,
    settings: BenchmarkSettings | None = None,
    refine: str | None = "1 ref. human",
    progress: bool = True,
) -> dict:
    """Notebook 05's correspondence benchmark, summarised (:func:`benchmark_summary`): the ``models`` ({label:
    network}) plus ``refine``'s network refined to each body as ``"<refine>, refined"`` (3D-CODED's pipeline:
    its code and a copy of its decoder, ``RefineConfig(steps=settings.refine_steps, what="latent+decoder")``), on
    ``settings.n_pairs`` random ordered pairs of ``bodies`` (default settings: :class:`BenchmarkSettings`)."""

    settings = BenchmarkSettings() if settings is None else settings
    pairs = random_pairs(len(bodies), settings.n_pairs, seed=settings.seed)
    models, refinements = dict(models), {}
    if refine is not None:
        if refine not in models:
            raise ValueError(f"human_benchmark: no model {refine!r} to refine (models: {sorted(models)})")
        refined = f"{refine}, refined"
        models[refined] = models[refine]
        refinements[refined] = RefineConfig(steps=settings.refine_steps, what="latent+decoder")
    bench = correspondence_benchmark(
        bodies,
        pairs,
        models,
        n_atlas_points=settings.n_atlas_points,
        icp_points=settings.icp_points,
        seed=settings.seed,
        progress=progress,
        refinements=refinements,
    )
    return benchmark_summary(bench)


def benchmark_summary(bench: dict, radii_cm=CURVE_RADII_CM) -> dict:
    """What notebook 05 shows of a :func:`correspondence_benchmark` result, small enough to keep (the per-vertex
    errors of 100 pairs are tens of MB). Distances in cm: the dataset's units (metres for anny) x 100.

      methods          {method: :func:`error_summary` of the errors in cm with the area weights (mean, median,
                       p90, p95, pair_best / pair_median / pair_worst, weighted_mean), plus within_5cm,
                       within_10cm (fractions of vertices) and mean_units (the mean in normalised units)}
      within, within_by_area   {method: [len(radii_cm)]} the "% within r" curves (fractions) at ``radii_cm``,
                       of vertices and of surface area
      per_pair_cm      {method: [n_pairs]} each pair's mean error
      per_vertex_cm    {method: float32 [n_vertices]} each vertex's error, mean over the pairs
      floor_cm         {model: mean distance of the true vertices to the body's own generated surface}
      body_fit_cm      {model: [n_bodies]} the same, per body (in ``bodies``' order)
      first_pair_areas float32 [n_vertices]: the vertex areas of the first pair's B
      pairs, bodies, n_vertices, scale (per pair's B), body_scale (per body), radii_cm
    """
    cm = {k: e * bench["scale"][:, None] * 100 for k, e in bench["errors"].items()}  # B's units -> metres -> cm
    area = bench["area_weights"]
    methods = {}
    for k, e in cm.items():
        s = error_summary(e, area)
        s["within_5cm"], s["within_10cm"] = (float(f) for f in fraction_within(e, [5, 10]))
        s["mean_units"] = error_summary(bench["errors"][k])["mean"]
        methods[k] = s
    fit = {k: d * bench["body_scale"][:, None] * 100 for k, d in bench["surface_distance"].items()}
    radii = np.asarray(radii_cm, np.float64)
    return {
        "pairs": [[int(a), int(b)] for a, b in bench["pairs"]],
        "bodies": [int(i) for i in bench["bodies"]],
        "n_vertices": int(area.shape[1]),
        "scale": np.asarray(bench["scale"], np.float64),
        "body_scale": np.asarray(bench["body_scale"], np.float64),
        "methods": methods,
        "radii_cm": radii,
        "within": {k: fraction_within(e, radii) for k, e in cm.items()},
        "within_by_area": {k: fraction_within(e, radii, area) for k, e in cm.items()},
        "per_pair_cm": {k: e.mean(1) for k, e in cm.items()},
        "per_vertex_cm": {k: e.mean(0).astype(np.float32) for k, e in cm.items()},
        "floor_cm": {k: float(d.mean()) for k, d in fit.items()},
        "body_fit_cm": {k: d.mean(1) for k, d in fit.items()},
        "first_pair_areas": np.asarray(area[0], np.float32),
    }

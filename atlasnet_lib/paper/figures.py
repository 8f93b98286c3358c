"""The paper's printed figures, as the notebooks and the reproduction compare with them (a leaf module: it imports
nothing). Groueix et al., CVPR 2018, Tables 1-3, the supplementary FAUST table and section 5.3."""

__all__ = ["PAPER_TABLE1", "PAPER_TABLE2", "PAPER_TABLE3", "PAPER_FAUST", "PAPER_PARAMETERIZATION"]

# Table 1 of the paper: CD x1e3, Metro x10 (None where the paper prints "-").
PAPER_TABLE1 = {
    "Oracle 2500 pts": (0.85, 1.56),
    "Oracle 125K pts": (None, 1.26),
    "Points baseline": (1.91, None),
    "Points baseline + normals": (2.15, 1.82),
    "Ours - 1 patch": (1.84, 1.53),
    "Ours - 1 sphere": (1.72, 1.52),
    "Ours - 5 patches": (1.57, 1.48),
    "Ours - 25 patches": (1.56, 1.47),
    "Ours - 125 patches": (1.51, 1.41),
}
# Table 2 (leave-one-category-out, CD x1e3): {category: {"LOO"|"All": (points baseline, 1 patch, 125 patches)}}.
PAPER_TABLE2 = {
    "chair": {"LOO": (3.66, 3.43, 2.69), "All": (1.88, 1.97, 1.55)},
    "car": {"LOO": (3.38, 2.96, 2.49), "All": (1.59, 2.28, 1.56)},
    "vessel": {"LOO": (2.90, 2.61, 1.81), "All": (1.69, 1.69, 1.23)},  # "watercraft"
    "airplane": {"LOO": (6.47, 6.15, 3.58), "All": (1.11, 1.04, 0.86)},  # "plane"
}
# Table 3 (single view, CD x1e3 on 1024 points after ICP): Points baseline and Ours, per category. The paper's
# cellphone column has no CC0 counterpart here.
PAPER_TABLE3 = {
    "airplane": (2.91, 2.54),
    "bench": (4.39, 3.91),
    "cabinet": (6.01, 5.39),
    "car": (4.45, 4.18),
    "chair": (7.24, 6.77),
    "display": (5.95, 6.71),
    "lamp": (7.42, 7.24),
    "loudspeaker": (10.4, 8.18),
    "rifle": (1.83, 1.63),
    "sofa": (6.65, 6.76),
    "table": (4.83, 4.35),
    "vessel": (4.65, 4.91),
}
# Supplementary FAUST table: CD x1e4, Metro x10.
PAPER_FAUST = {"25 patches": (15.47, 11.62), "1 Sphere": (15.78, 15.22), "1 Ref. Human": (16.39, 13.46)}
# Section 5.3, "Mesh parameterization": average per-triangle distortion (E_a, E_s; 1 = undistorted) of the inferred
# atlas, and after optimising it (AQP, Kovalsky et al. 2016).
PAPER_PARAMETERIZATION = {"inferred atlas": (1.9004, 6.1613), "optimised": (1.0016, 1.025)}

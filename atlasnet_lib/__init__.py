"""AtlasNet (Groueix et al., CVPR 2018) for notebooks: a trained network, your own shape, a mesh in your file's frame.

    import atlasnet_lib as an

    model = an.pretrained("ae_25patches")                     # a shipped network (checkpoints/laptop of a clone)
    result = an.reconstruct(model, "chair.obj", refine=100, up="auto")
    result.save("chair_atlas.ply")                             # in chair.obj's own frame and units
    an.texture(result).save("chair_atlas.glb")                 # a textured GLB (SLIM per patch)
    an.correspond(model, "chair.obj", "other_chair.obj").save("chair_to_chair")

The parts: :mod:`.config`, :mod:`.templates`, :mod:`.models`, :mod:`.losses`, :mod:`.meshing`, :mod:`.poisson`,
:mod:`.metrics`, :mod:`.evaluation`, :mod:`.refine`, :mod:`.orientation`, :mod:`.correspondences`,
:mod:`.parameterization`, :mod:`.data`, :mod:`.precision`, :mod:`.training`, :mod:`.checkpoints`, :mod:`.record`,
:mod:`.files` (every file written); ``docs/library.md`` maps them. The paper's reproduction (its tables, the kept
results, the notebooks' tooling) is :mod:`.paper`, built on the library and never imported by it.
"""

from .api import (
    Correspondence,
    Reconstruction,
    Textured,
    available,
    correspond,
    describe,
    evaluate,
    load,
    pretrained,
    reconstruct,
    texture,
)
from .config import AtlasNetConfig, preset

__version__ = "0.1.0"

__all__ = [
    "pretrained",
    "load",
    "available",
    "describe",
    "evaluate",
    "reconstruct",
    "correspond",
    "texture",
    "Reconstruction",
    "Correspondence",
    "Textured",
    "AtlasNetConfig",
    "preset",
    "__version__",
]

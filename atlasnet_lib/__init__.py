"""AtlasNet (Groueix et al., CVPR 2018) for notebooks: templates, models, exact Chamfer, meshing, metrics."""

__version__ = "0.1.0"

# The notebooks' tooling (quick/retrain modes, the repository's folders, the laptop checkpoints, the notebook
# runner) is in atlasnet_lib.notebook; nothing here depends on a clone of the project.

"""Data for AtlasNet: the CC0 object set, anny humans, and loaders for the real ShapeNet / FAUST layouts.

from atlasnet_lib.data import ShapeNetDataset, HumansDataset, ensure_caches, open_dataset
ensure_caches()                               # builds $ATLASNET_CACHE once (slow), then reuses it
train = ShapeNetDataset(split="train")        # CC0 objects; root=<AtlasNet data dir> for real ShapeNet
test = open_dataset("humans", "test", cfg)    # by a --data spec (objects, humans, shapenet:DIR, ...)
"""

from .dataset import FaustDataset, FirstItems, MeshFolderDataset, Record, ShapeDataset, ShapeNetDataset
from .formats import CATEGORY_SYNSETS, composite_on_white, read_points, read_render
from .humans import HumansDataset, build_humans, load_humans
from .meshes import Mesh, load_mesh
from .objects import canonical_mesh, list_objects, preprocess_objects, split_names
from .paths import cache_root, configure_anny_cache, data_root
from .plots import contact_sheet
from .sampling import sample_surface
from .scanner import virtual_scan
from .sources import open_dataset
from .transforms import augment, normalization_params
from .warped_renders import VariantRenders


def ensure_caches(cache=None, root=None, seed=0, workers=2):
    """Build (or reuse) both caches: the CC0 objects in AtlasNet's layout and the 2,300 anny bodies (``N_BODIES``).

    Args:
        cache: the cache folder (default: ``$ATLASNET_CACHE``, see :func:`cache_root`).
        root: the CC0 object set (default: ``$ATLASNET_DATA``, see :func:`data_root`).
        seed: seed of the objects' scans and renders and of the bodies' parameters.
        workers: processes that scan and render the objects.

    Returns:
        dict: ``objects``, :func:`preprocess_objects`'s report; ``humans``, the body file's path (str);
        ``humans_seconds``, wall time of the body build, in seconds (0.0 when the file was reused).
    """
    objects = preprocess_objects(root=root, cache=cache, seed=seed, workers=workers)
    humans_path, humans_seconds, _ = build_humans(cache=cache, seed=seed)
    return {"objects": objects, "humans": str(humans_path), "humans_seconds": humans_seconds}

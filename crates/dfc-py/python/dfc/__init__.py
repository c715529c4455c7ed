"""dfc: fast, robust global point-cloud registration.

Two scans of the same place in (``(N, 3)`` float arrays), the rigid transform
``target_from_source`` (4x4, ``p_target = T @ p_source``) out, with no initial guess::

    import dfc
    source = dfc.read_ply("tests/data/demo/cloud_bin_1.ply")
    target = dfc.read_ply("tests/data/demo/cloud_bin_0.ply")
    result = dfc.register(source, target, preset="indoor")
    print(result.target_from_source, result.verified)

Many fragments of one scene in, one ``world_from_fragment`` per fragment out (the first
fragment's frame is the world): ``dfc.register_multiway([cloud0, cloud1, ...], preset="indoor")``.

A pose you already have refined by ICP (point-to-point, point-to-plane, generalized ICP):
``dfc.refine(source, target, init)``; a pose measured (fitness, inlier RMSE, information matrix):
``dfc.evaluate(source, target, transform, threshold_m)``; a picture of a result (PNG):
``dfc.render(source, target, result, "result.png")``.

Every call releases the GIL while it works. Bad arrays and options raise ``ValueError``, file
problems ``OSError``, a model that cannot be used ``dfc.ModelError``, a missing or failing ONNX
Runtime library ``dfc.OnnxRuntimeError`` (both subclasses of ``dfc.DfcError``), other failures
``dfc.DfcError``.

dfc works in a child created by ``os.fork()`` (multiprocessing's fork start method,
``ProcessPoolExecutor`` on Linux, PyTorch ``DataLoader`` workers), even after the parent has
used it: the work runs in thread pools built per process, dropped in the child at the fork.
"""

import os as _os

from dfc._dfc import (
    Config,
    DfcError,
    Evaluation,
    Multiway,
    ModelError,
    OnnxRuntimeError,
    Refinement,
    Registrar,
    Registration,
    __version__,
    estimate_normals,
    evaluate,
    fpfh,
    match_features,
    read_cloud,
    read_ply,
    refine,
    register,
    register_correspondences,
    register_many,
    register_multiway,
    render,
    voxel_down,
    write_cloud,
    write_ply,
)
from dfc._dfc import _after_fork_in_child

# A forked child has none of the parent's worker threads: it builds its own pools (see above).
if hasattr(_os, "register_at_fork"):  # not on Windows, which has no fork
    _os.register_at_fork(after_in_child=_after_fork_in_child)

__all__ = [
    "Config",
    "DfcError",
    "Evaluation",
    "Multiway",
    "ModelError",
    "OnnxRuntimeError",
    "Refinement",
    "Registrar",
    "Registration",
    "__version__",
    "estimate_normals",
    "evaluate",
    "fpfh",
    "match_features",
    "read_cloud",
    "read_ply",
    "refine",
    "register",
    "register_correspondences",
    "register_many",
    "register_multiway",
    "render",
    "voxel_down",
    "write_cloud",
    "write_ply",
]

"""Pure functions of images and point clouds: segmentation, descriptors, 2-D and 3-D baselines.

Arrays go in, descriptors come out. It never imports pybullet or cell.
"""

from perception.exceptions import InvalidInputError, PerceptionError

__all__ = ["InvalidInputError", "PerceptionError"]

# Face describers (seed 000): exported lazily, so importing perception.frames (every camera
# does) does not load OpenCV, scipy and mahotas.
_FACE_EXPORTS = {
    "DEFAULT_DESCRIBER": "perception.base",
    "FaceDescriber": "perception.base",
    "FaceDescriptor": "perception.base",
    "Match": "perception.base",
    "SharedAtom": "perception.base",
    "describer_names": "perception.base",
    "descriptor_from_dict": "perception.base",
    "make_describer": "perception.base",
    "register_describer": "perception.base",
    "Background": "perception.segmentation",
    "ObjectGeometry": "perception.segmentation",
    "segment_series": "perception.segmentation",
    "MLNDescriber": "perception.mln_describer",
    "MLNDescriptor": "perception.mln",
    "YawEstimate": "perception.mln",
    "relative_yaw": "perception.mln",
    "NoObjectError": "perception.exceptions",
    "UnknownFaceDescriberError": "perception.exceptions",
}
__all__ += sorted(_FACE_EXPORTS)


def __getattr__(name: str):
    if name in _FACE_EXPORTS:
        import importlib

        return getattr(importlib.import_module(_FACE_EXPORTS[name]), name)
    raise AttributeError(f"module 'perception' has no attribute {name!r}")


# Point-cloud describers (seed 001), lazy for the same reason; the face __getattr__ serves them.
_CLOUD_EXPORTS = {
    "DEFAULT_CLOUD_DESCRIBER": "perception.pointcloud",
    "CloudDescriber": "perception.pointcloud",
    "PointCloud": "perception.pointcloud",
    "cloud_describer_names": "perception.pointcloud",
    "make_cloud_describer": "perception.pointcloud",
    "read_pcd": "perception.pointcloud",
    "write_pcd": "perception.pointcloud",
    "PCDError": "perception.exceptions",
    "UnknownDescriberError": "perception.exceptions",
    "DescriberUnavailableError": "perception.exceptions",
}
_FACE_EXPORTS.update(_CLOUD_EXPORTS)
__all__ += sorted(_CLOUD_EXPORTS)

"""ACLFiber: Python side of the fiber model of the ACL (Martelli et al. 1996).

Specimen files and trajectories: ``aclfiber.specimen``, ``aclfiber.trajectory``.
"""

__version__ = "0.1.0"


def fmu_path(version=2):
    """The ACLFiber FMU of the default specimen (:func:`aclfiber.build.fmu_path`)."""
    from .build import fmu_path as path

    return path(version)

"""Surface encoding (Section II-B): uv frame, Gaussian-kernel height function, orientation prior."""

from scp_wbc.surface.frame import SurfaceFitError, SurfaceFrame, fit_frame
from scp_wbc.surface.kernel_surface import KernelSurface, fit_kernel_surface
from scp_wbc.surface.model import OutsideDomainError, Projection, SurfaceConfig, SurfaceModel
from scp_wbc.surface.orientation import OrientationPrior

__all__ = [
    "KernelSurface", "OrientationPrior", "OutsideDomainError", "Projection", "SurfaceConfig",
    "SurfaceFitError", "SurfaceFrame", "SurfaceModel", "fit_frame", "fit_kernel_surface",
]

"""fisherview: plan aerial photogrammetry flights by predicting reconstruction quality.

Implements and extends Lim et al., "Fisher Information Based Active Planning for Aerial
Photogrammetry", ICRA 2023. The public contract::

    import fisherview as fv
    terrain = fv.Terrain.synthetic("valley", resolution=5.0)   # or fv.read_terrain("dem.tif", roi="roi.geojson")
    camera = fv.Camera(1440, 1080, 90.0)
    imap = fv.InformationMap(terrain, camera)
    imap.add([fv.Viewpoint.nadir((x, y, z)), ...])
    imap.bounds(), imap.uncertainty(), imap.gains([...])
"""

from .camera import PAPER_CAMERA, Camera, Viewpoint
from .errors import InputError
from .information import InformationMap
from .io.geotiff import read_terrain
from .terrain import Terrain

__all__ = ["Camera", "Viewpoint", "InformationMap", "Terrain", "InputError", "PAPER_CAMERA", "read_terrain"]
__version__ = "0.1.0"

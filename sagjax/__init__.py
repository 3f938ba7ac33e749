"""sagjax: the sag of an overhead conductor from one photo and two laser ranges.

Public surface (everything else is internal):

- `measure`, `measure_many`: record -> `Measurement`.
- `measure_photo`: every conductor of one photo -> a list of `Measurement`.
- `Record`, `load_record`, `load_records`, `record_from_dict`: the inputs a
  crew collects (`load_records`: one per conductor of a photo).
- `Camera`, `load_camera`: OpenCV-convention camera model.
- `paper_a_grid`: the paper's literal curvature grid.
- errors: `RecordError`, `CameraError`, `ImageError`, `MeasureError`.
- `sagjax.synth`: synthetic scenes with known truth; `sagjax.plot`: pictures.
- `sagjax.campaign`: many records on a Dask cluster into a Parquet table
  (needs the `campaign` extra); `sagjax.report`: the HTML span report.
"""

from ._camera import Camera as Camera
from ._camera import CameraError as CameraError
from ._camera import load_camera as load_camera
from ._imageio import ImageError as ImageError
from ._imageio import read_gray as read_gray
from ._measure import MeasureError as MeasureError
from ._measure import measure as measure
from ._measure import measure_many as measure_many
from ._paper import paper_a_grid as paper_a_grid
from ._photo import measure_photo as measure_photo
from ._record import Record as Record
from ._record import RecordError as RecordError
from ._record import load_record as load_record
from ._record import load_records as load_records
from ._record import record_from_dict as record_from_dict
from ._result import Measurement as Measurement

__version__ = "0.1.0"

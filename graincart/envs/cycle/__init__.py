"""The unload-cycle tasks of ``GrainCart-v0`` (keyword ``task``), one module each.

* ``approach`` (:mod:`.approach`): the cart starts staged at rest 50-150 m away on harvested
  ground and must merge into the formation slot before the auger (in ``auto`` mode) can
  unload; the combine keeps harvesting, and with a full tank it stops (idle time).
* ``depart`` (:mod:`.depart`): the cart starts in formation; once the auger has emptied the
  tank it must peel away over harvested ground, clear of the combine, without cutting in
  front of it (standing crop).
* ``even-fill`` (:mod:`.even_fill`): formation following with a spout target that moves
  along the bin from front to back as the tank empties; the bin's fill profile is scored.

``approach`` and ``depart`` run on a :class:`~graincart.envs.crop.CropGrid` laid round the
combine's path (:mod:`.ground`), so the world holds the combine when its tank is full and
counts crop run over, as the fleet world does.
"""

from graincart.envs.cycle.approach import ApproachTask
from graincart.envs.cycle.depart import DepartTask
from graincart.envs.cycle.even_fill import EvenFillTask

CYCLE_TASKS = {"approach": ApproachTask, "depart": DepartTask, "even-fill": EvenFillTask}
"""Task class by ``task=`` name."""

__all__ = ["CYCLE_TASKS", "ApproachTask", "DepartTask", "EvenFillTask"]

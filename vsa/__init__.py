"""vsa-slmpc: successive-linearization MPC of variable stiffness actuated robots, a runnable reproduction.

Book chapter: ``book/00_introduction.ipynb``. The layers, each importing only those below it:
``vsa.core`` (the method, chapters 1-7), ``vsa.fast`` (opt-in accelerators) and ``vsa.lab``
(simulation, emulation, estimation), ``vsa.plotting``, and on top ``vsa.experiment``,
``vsa.sweep`` and the command line ``vsa.cli``. The names below are the ones the chapters use most:

>>> import vsa
>>> model = vsa.VSAModel()
>>> res = vsa.simulate(vsa.SLMPC(model), model, vsa.paper_reference(duration=0.1))
>>> res.u.shape
(11, 3)
"""
from .core.model import VSAModel
from .core.nmpc import NMPC
from .core.params import Constraints, VSAParams
from .core.rti import RTI
from .core.slmpc import SLMPC
from .lab.metrics import rmse_deg
from .lab.reference import Reference, paper_reference
from .lab.simulate import simulate

__version__ = "0.2.0"

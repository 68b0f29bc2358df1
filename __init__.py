"""jitterloop: networked control under timing uncertainty.

The adaptive pole-placement loop of the seed paper (sensor, controller and
actuator on a CAN bus), run in process or as Zenoh services, recorded to
MCAP and Rerun, and analysed: ISE, parameter convergence, and the mismatch
diagnosis that says what physics a model leaves out.

Subpackages, in import order (each imports only those before it):

``jitterloop.protocol``
    the wire contract: DBC, frame codec, CAN bit timing, keys, SecOC.
``jitterloop.plant``
    the physics: LTI plants, fractional-delay discretisation, simulator,
    non-ideal effects, ARX and RLS.
``jitterloop.analysis``
    everything that reads recordings: metrics, tables, figures, diagnosis.
``jitterloop.services``
    the nodes, the runtimes, deployment, studies and the command line.

The repository keeps these as top-level folders; the build maps them under
this one package (``package-dir`` in ``pyproject.toml``).
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("jitterloop")
except _metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["__version__"]

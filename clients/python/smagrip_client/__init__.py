"""A small client for the smagrip daemon (docs/api.md): setpoints, grasp jobs and
their recordings, runs, telemetry.

    from smagrip_client import Client
    with Client("http://127.0.0.1:8080") as c:   # token from $SMAGRIP_TOKEN
        c.set_setpoint(45)
        c.wait_settled(45)
"""

from .client import Client, SmagripError, Stream
from .models import Attempt, GraspJob, Run, Sample, Spring, Status

__all__ = ["Client", "SmagripError", "Stream", "Attempt", "GraspJob", "Run", "Sample", "Spring", "Status"]
__version__ = "0.1.0"

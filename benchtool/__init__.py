"""benchtool: bench-rig and flight-log analysis for event-triggered quadcopter attitude control.

Data flows devices -> procedures -> records -> analysis -> report, with one shared model
(`benchtool.model`) of the saturating controller and its triggering rules.
"""

__version__ = "0.1.0"

"""State estimation: the navigation EKF and its sample/output types."""
from autopilot.estimator.ekf import Ekf
from autopilot.estimator.params import EkfParams
from autopilot.estimator.samples import (BaroSample, EstimatorFlags, EstimatorOutput, GpsSample,
                                         ImuSample, MagSample)
from autopilot.estimator.status import EkfCounters, EkfStatus, TestRatios

__all__ = ["BaroSample", "Ekf", "EkfCounters", "EkfParams", "EkfStatus", "EstimatorFlags",
           "EstimatorOutput", "GpsSample", "ImuSample", "MagSample", "TestRatios"]

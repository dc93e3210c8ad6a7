//! Reproducibility statistics (paper eq. 9-10 and the F-test).

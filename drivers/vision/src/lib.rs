//! Vision with OpenCV, behind the `Vision` and `Camera` traits of `labflow-drivers`.

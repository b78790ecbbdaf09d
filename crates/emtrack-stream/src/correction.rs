//! The correction beyond the model (`emtrack_calib::correction`) under the path the
//! streaming modules use.

pub use emtrack_calib::correction::Correction;

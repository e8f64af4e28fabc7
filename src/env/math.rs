//! Math kernels for the batched dynamics. (Placeholder: std sin/cos; to be replaced by a vectorizable
//! polynomial.)

#[inline]
pub fn sin_cos(x: f32) -> (f32, f32) {
    x.sin_cos()
}

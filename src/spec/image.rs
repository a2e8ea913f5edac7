//! The network's input: normalisation and padding.

/// ImageNet mean and standard deviation (RGB), as PSMNet and the reference model use.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// The network's default padding multiple.
pub const PAD_MULTIPLE: u32 = 32;

/// `(h, w)` rounded up to multiples of `multiple`.
pub fn padded_size(h: u32, w: u32, multiple: u32) -> (u32, u32) {
    (h.next_multiple_of(multiple), w.next_multiple_of(multiple))
}

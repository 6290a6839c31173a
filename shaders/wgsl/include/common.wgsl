// Helpers every kernel may use. Points travel as raw u32 words, so validity
// is judged on the bits and no NaN/Inf assumption of a shader compiler
// changes which points count.

// Not NaN or +-Inf: the exponent is not all ones.
fn finite_bits(b: u32) -> bool {
    return (b & 0x7f800000u) != 0x7f800000u;
}

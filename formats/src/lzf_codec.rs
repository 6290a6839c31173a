//! LZF (liblzf) codec, as used by PCD's `binary_compressed` data.
//!
//! Written here rather than pulled in because the decoder must never panic or
//! over-allocate on hostile input, and the format is tiny:
//! a control byte `c < 32` starts a literal run of `c + 1` bytes; otherwise
//! `len = c >> 5` (7 means "add the next byte") and the back-reference is
//! `((c & 0x1f) << 8 | next) + 1` bytes behind the output end, copying
//! `len + 2` bytes (the copy may overlap its own output).

/// Longest literal run one control byte can announce.
const MAX_LITERAL: usize = 32;
/// Farthest back-reference the 13-bit offset can express.
const MAX_OFFSET: usize = 1 << 13;
/// Longest match: 2 + 7 + 255.
const MAX_MATCH: usize = 264;
/// A 3-byte back-reference expands to at most 264 bytes, so no valid stream
/// decodes to more than this many bytes per input byte. Used to cap the
/// up-front allocation when a header claims an absurd uncompressed size.
const MAX_EXPANSION: usize = MAX_MATCH / 3 + 1;

/// Decodes `input`, which must expand to exactly `expected_len` bytes.
pub(crate) fn decompress(input: &[u8], expected_len: usize) -> Result<Vec<u8>, &'static str> {
    let cap = expected_len.min(input.len().saturating_mul(MAX_EXPANSION));
    let mut out = Vec::with_capacity(cap);
    let mut i = 0;
    while let Some(&ctrl) = input.get(i) {
        i += 1;
        let ctrl = usize::from(ctrl);
        if ctrl < MAX_LITERAL {
            let len = ctrl + 1;
            let run = input.get(i..i + len).ok_or("literal run runs past the end of the stream")?;
            if out.len() + len > expected_len {
                return Err("stream decodes to more bytes than declared");
            }
            out.extend_from_slice(run);
            i += len;
        } else {
            let mut len = ctrl >> 5;
            if len == 7 {
                len += usize::from(*input.get(i).ok_or("stream ends inside a back-reference")?);
                i += 1;
            }
            let low = usize::from(*input.get(i).ok_or("stream ends inside a back-reference")?);
            i += 1;
            let len = len + 2;
            let back = ((ctrl & 0x1f) << 8 | low) + 1;
            if back > out.len() {
                return Err("back-reference points before the start of the output");
            }
            if out.len() + len > expected_len {
                return Err("stream decodes to more bytes than declared");
            }
            let start = out.len() - back;
            if back >= len {
                out.extend_from_within(start..start + len);
            } else {
                // Overlapping copy (run-length style): byte by byte, in order.
                for k in start..start + len {
                    let b = out[k];
                    out.push(b);
                }
            }
        }
    }
    if out.len() != expected_len {
        return Err("stream decodes to fewer bytes than declared");
    }
    Ok(out)
}

/// Encodes `input` as an LZF stream (greedy matching with a one-entry hash
/// table per 3-byte prefix, like liblzf). Never fails; incompressible input
/// grows by one byte per 32.
pub(crate) fn compress(input: &[u8]) -> Vec<u8> {
    const HASH_BITS: u32 = 14;
    let hash = |p: usize| -> usize {
        let v = u32::from(input[p]) << 16 | u32::from(input[p + 1]) << 8 | u32::from(input[p + 2]);
        (v.wrapping_mul(2_654_435_761) >> (32 - HASH_BITS)) as usize
    };
    // Position + 1 of the last occurrence of each hashed prefix (0 = none).
    let mut table = vec![0usize; 1 << HASH_BITS];
    let mut out = Vec::with_capacity(input.len() + input.len() / MAX_LITERAL + 1);
    let mut literal_start = 0;
    let mut i = 0;
    while i + 2 < input.len() {
        let h = hash(i);
        let candidate = table[h];
        table[h] = i + 1;
        if let Some(r) = candidate.checked_sub(1)
            && i - r <= MAX_OFFSET
            && input[r..r + 3] == input[i..i + 3]
        {
            let max_len = MAX_MATCH.min(input.len() - i);
            let mut len = 3;
            while len < max_len && input[r + len] == input[i + len] {
                len += 1;
            }
            push_literals(&mut out, &input[literal_start..i]);
            let offset = i - r - 1;
            let code = len - 2;
            // `offset < 8192`, so its high part fits the control byte's 5 bits.
            let high = (offset >> 8) as u8;
            if code < 7 {
                out.push((code as u8) << 5 | high);
            } else {
                out.push(7 << 5 | high);
                out.push((code - 7) as u8);
            }
            out.push((offset & 0xff) as u8);
            // Remember the prefixes inside the match too: better ratios on
            // the long NaN runs of organised clouds.
            for p in i + 1..(i + len).min(input.len().saturating_sub(2)) {
                table[hash(p)] = p + 1;
            }
            i += len;
            literal_start = i;
        } else {
            i += 1;
        }
    }
    push_literals(&mut out, &input[literal_start..]);
    out
}

fn push_literals(out: &mut Vec<u8>, literals: &[u8]) {
    for run in literals.chunks(MAX_LITERAL) {
        // `run.len()` is 1..=32, so `len - 1` fits the 5 literal bits.
        out.push((run.len() - 1) as u8);
        out.extend_from_slice(run);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn samples() -> Vec<Vec<u8>> {
        let mut noise = Vec::new();
        let mut state = 0x1234_5678_u32;
        for _ in 0..10_000 {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            noise.push(state as u8);
        }
        let nan_runs: Vec<u8> = (0..20_000)
            .flat_map(|k: u32| if k % 700 < 500 { f32::NAN.to_le_bytes() } else { (k as f32 * 0.001).to_le_bytes() })
            .collect();
        vec![Vec::new(), vec![7], vec![1, 2], b"abcabcabcabcabcabcabc".to_vec(), vec![0; 100_000], noise, nan_runs]
    }

    #[test]
    fn round_trips() {
        for s in samples() {
            let c = compress(&s);
            assert_eq!(decompress(&c, s.len()).as_deref(), Ok(&s[..]));
        }
    }

    /// Our streams decode with an independent implementation and vice versa.
    #[test]
    fn interoperates_with_lzf_crate() {
        for s in samples().into_iter().filter(|s| !s.is_empty()) {
            let ours = compress(&s);
            assert_eq!(::lzf::decompress(&ours, s.len()).ok().as_deref(), Some(&s[..]));
            if let Ok(theirs) = ::lzf::compress(&s) {
                assert_eq!(decompress(&theirs, s.len()).as_deref(), Ok(&s[..]));
            }
        }
    }

    #[test]
    fn rejects_malformed_streams() {
        // Literal run longer than the input.
        assert!(decompress(&[5, 1, 2], 6).is_err());
        // Back-reference with nothing decoded yet.
        assert!(decompress(&[0x20, 0x00], 3).is_err());
        // Back-reference cut off after its control byte.
        assert!(decompress(&[0, 9, 0xe0], 10).is_err());
        // More output than declared, and less.
        assert!(decompress(&[2, 1, 2, 3], 2).is_err());
        assert!(decompress(&[2, 1, 2, 3], 4).is_err());
        // Huge declared size with a tiny stream must fail, not allocate it.
        assert!(decompress(&[0, 1], usize::MAX).is_err());
    }
}

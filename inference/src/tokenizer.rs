//! Instruction tokenizers.
//!
//! The ImagineUAV text encoder (umT5) needs its own SentencePiece tokenizer, which ships with the
//! model; plug it in through [`Tokenizer`]. [`HashTokenizer`] is the trivial word-hash tokenizer
//! that goes with the generated test text encoder: it is deterministic and allocation-free, and
//! it is *not* the real model's tokenizer.

/// Turns an instruction into a fixed-length row of token ids.
pub trait Tokenizer: Send {
    /// Writes `out.len()` ids for `text` into `out` (padding with the pad id).
    fn encode(&self, text: &str, out: &mut [i64]);
}

/// Word hash: lower-cased alphanumeric words, FNV-1a 64 modulo (vocab - 1), plus 1; 0 pads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HashTokenizer {
    /// Vocabulary size of the text encoder (>= 2).
    pub vocab_size: i64,
}

impl Tokenizer for HashTokenizer {
    fn encode(&self, text: &str, out: &mut [i64]) {
        out.fill(0);
        let m = (self.vocab_size - 1).max(1) as u64;
        let words = text
            .split(|c: char| !c.is_alphanumeric())
            .filter(|w| !w.is_empty());
        for (slot, w) in out.iter_mut().zip(words) {
            let mut h: u64 = 0xcbf2_9ce4_8422_2325;
            for c in w.chars().flat_map(char::to_lowercase) {
                let mut buf = [0u8; 4];
                for b in c.encode_utf8(&mut buf).bytes() {
                    h ^= u64::from(b);
                    h = h.wrapping_mul(0x0000_0100_0000_01b3);
                }
            }
            *slot = (h % m) as i64 + 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_hash_case_insensitively_and_pad() {
        let t = HashTokenizer { vocab_size: 64 };
        let mut a = [0i64; 6];
        let mut b = [0i64; 6];
        t.encode("Fly to the red Car!", &mut a);
        t.encode("fly  to THE red car", &mut b);
        assert_eq!(a, b);
        assert!(a[..5].iter().all(|&v| (1..64).contains(&v)));
        assert_eq!(a[5], 0);
        let mut short = [0i64; 2];
        t.encode("one two three", &mut short);
        assert!(short.iter().all(|&v| v > 0));
    }
}

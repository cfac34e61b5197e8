//! Nearest lexicon words to an unknown word (Levenshtein distance, ASCII case-folded), for
//! the parser's error message. Fixed-size buffers: no allocation.

use super::lexicon::LEXICON;

/// Longest word compared; longer words get no suggestions.
const MAX_LEN: usize = 32;

/// Up to three suggested words, nearest first (ties in lexicon order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Suggestions {
    words: [&'static str; 3],
    len: u8,
}

impl Suggestions {
    pub fn as_slice(&self) -> &[&'static str] {
        self.words.get(..usize::from(self.len)).unwrap_or(&[])
    }
}

/// Edit distance between `a` (any case) and `b` (lower case), or `None` if either is longer
/// than [`MAX_LEN`] bytes.
fn distance(a: &str, b: &str) -> Option<usize> {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() > MAX_LEN || b.len() > MAX_LEN {
        return None;
    }
    let mut row = [0usize; MAX_LEN + 1];
    for (j, r) in row.iter_mut().enumerate() {
        *r = j;
    }
    for (i, &ca) in a.iter().enumerate() {
        let ca = ca.to_ascii_lowercase();
        let mut diag = row.first().copied().unwrap_or(0); // row[i-1][j-1]
        if let Some(r0) = row.first_mut() {
            *r0 = i + 1;
        }
        for (j, &cb) in b.iter().enumerate() {
            let up = row.get(j + 1).copied().unwrap_or(usize::MAX); // row[i-1][j]
            let left = row.get(j).copied().unwrap_or(usize::MAX); // row[i][j-1]
            let sub = diag + usize::from(ca != cb);
            let v = sub.min(up.saturating_add(1)).min(left.saturating_add(1));
            diag = up;
            if let Some(r) = row.get_mut(j + 1) {
                *r = v;
            }
        }
    }
    row.get(b.len()).copied()
}

/// The nearest lexicon words to `word` within a distance that grows with its length.
pub(crate) fn suggest(word: &str) -> Suggestions {
    let limit = 1 + word.len() / 3;
    let mut best: [(usize, &'static str); 3] = [(usize::MAX, ""); 3];
    for entry in LEXICON {
        for w in entry.phrase.split(' ') {
            let Some(d) = distance(word, w) else { continue };
            if d > limit || best.iter().any(|(_, b)| *b == w) {
                continue;
            }
            // insert keeping (distance, first seen) order
            if let Some(pos) = best.iter().position(|(bd, _)| d < *bd) {
                best.copy_within(pos..2, pos + 1);
                if let Some(slot) = best.get_mut(pos) {
                    *slot = (d, w);
                }
            }
        }
    }
    let mut out = Suggestions {
        words: [""; 3],
        len: 0,
    };
    for (d, w) in best {
        if d != usize::MAX {
            if let Some(slot) = out.words.get_mut(usize::from(out.len)) {
                *slot = w;
                out.len += 1;
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances() {
        assert_eq!(distance("kitten", "sitting"), Some(3));
        assert_eq!(distance("Blue", "blue"), Some(0));
        assert_eq!(distance("", "abc"), Some(3));
        assert_eq!(distance("cirlce", "circle"), Some(2));
    }

    #[test]
    fn nearest_words_first() {
        assert_eq!(suggest("blu").as_slice().first(), Some(&"blue"));
        assert_eq!(suggest("cirlce").as_slice().first(), Some(&"circle"));
        let g = suggest("glases");
        assert!(
            g.as_slice().contains(&"glasses") && g.as_slice().contains(&"glass"),
            "{g:?}"
        );
        assert!(suggest("qqqqqqqqqqqq").as_slice().is_empty());
    }
}

//! BERT's WordPiece tokenizer as Hugging Face `tokenizers` runs it for uncased models:
//! clean text, spaces around CJK characters, lower case with accents stripped, split on
//! whitespace and punctuation, greedy longest-match WordPiece with `##` continuations,
//! `[CLS] … [SEP]`.

use std::collections::HashMap;
use std::path::Path;

use unicode_normalization::UnicodeNormalization;
use unicode_normalization::char::is_combining_mark;

use crate::clip_tokenizer::TokenizerError;

#[derive(Debug, Clone)]
pub struct WordPiece {
    vocab: HashMap<String, u32>,
    pub cls: u32,
    pub sep: u32,
    pub pad: u32,
    pub unk: u32,
    pub lowercase: bool,
    pub max_chars_per_word: usize,
}

impl WordPiece {
    /// From a `tokenizer.json` with a WordPiece model.
    pub fn from_tokenizer_json(path: &Path) -> Result<Self, TokenizerError> {
        let err = |reason: String| TokenizerError::File {
            path: path.display().to_string(),
            reason,
        };
        let j = crate::clip_tokenizer::read_tokenizer_json(path, "WordPiece")?;
        let model = &j["model"];
        let vocab: HashMap<String, u32> = serde_json::from_value(model["vocab"].clone())
            .map_err(|e| err(format!("bad vocab: {e}")))?;
        let lowercase = j["normalizer"]["lowercase"].as_bool().unwrap_or(true);
        let max = model["max_input_chars_per_word"].as_u64().unwrap_or(100) as usize;
        Self::new(vocab, lowercase, max).map_err(err)
    }

    /// From a `vocab.txt` (one token a line; ids are line numbers).
    pub fn from_vocab_txt(path: &Path, lowercase: bool) -> Result<Self, TokenizerError> {
        let text = std::fs::read_to_string(path).map_err(|e| TokenizerError::File {
            path: path.display().to_string(),
            reason: e.to_string(),
        })?;
        let vocab = text
            .lines()
            .enumerate()
            .map(|(i, l)| (l.to_string(), i as u32))
            .collect();
        Self::new(vocab, lowercase, 100).map_err(|reason| TokenizerError::File {
            path: path.display().to_string(),
            reason,
        })
    }

    fn new(vocab: HashMap<String, u32>, lowercase: bool, max: usize) -> Result<Self, String> {
        let get = |t: &str| {
            vocab
                .get(t)
                .copied()
                .ok_or(format!("vocabulary has no {t}"))
        };
        Ok(Self {
            cls: get("[CLS]")?,
            sep: get("[SEP]")?,
            pad: get("[PAD]")?,
            unk: get("[UNK]")?,
            vocab,
            lowercase,
            max_chars_per_word: max,
        })
    }

    fn normalize(&self, text: &str) -> String {
        let mut s = String::with_capacity(text.len());
        for c in text.chars() {
            let cp = c as u32;
            if cp == 0 || cp == 0xfffd || (c.is_control() && !matches!(c, '\t' | '\n' | '\r')) {
                continue;
            }
            if c.is_whitespace() {
                s.push(' ');
            } else if is_cjk(cp) {
                s.push(' ');
                s.push(c);
                s.push(' ');
            } else {
                s.push(c);
            }
        }
        if self.lowercase {
            s.nfd()
                .filter(|&c| !is_combining_mark(c))
                .collect::<String>()
                .to_lowercase()
        } else {
            s
        }
    }

    /// Token ids with `[CLS]` and `[SEP]`, at most `max_len` in all.
    pub fn encode(&self, text: &str, max_len: usize) -> Vec<u32> {
        let mut ids = vec![self.cls];
        'words: for word in self.normalize(text).split(' ').flat_map(split_punctuation) {
            if word.is_empty() {
                continue;
            }
            let chars: Vec<char> = word.chars().collect();
            if chars.len() > self.max_chars_per_word {
                ids.push(self.unk);
                continue;
            }
            let mut pieces = Vec::new();
            let mut start = 0;
            while start < chars.len() {
                let mut end = chars.len();
                let mut found = None;
                while start < end {
                    let mut sub: String = chars[start..end].iter().collect();
                    if start > 0 {
                        sub = format!("##{sub}");
                    }
                    if let Some(&id) = self.vocab.get(&sub) {
                        found = Some(id);
                        break;
                    }
                    end -= 1;
                }
                match found {
                    Some(id) => {
                        pieces.push(id);
                        start = end;
                    }
                    None => {
                        ids.push(self.unk);
                        continue 'words;
                    }
                }
            }
            ids.extend(pieces);
        }
        ids.truncate(max_len.max(2) - 1);
        ids.push(self.sep);
        ids
    }
}

fn is_cjk(cp: u32) -> bool {
    matches!(cp, 0x4E00..=0x9FFF | 0x3400..=0x4DBF | 0x20000..=0x2A6DF | 0x2A700..=0x2B73F
        | 0x2B740..=0x2B81F | 0x2B820..=0x2CEAF | 0xF900..=0xFAFF | 0x2F800..=0x2FA1F)
}

fn is_punctuation(c: char) -> bool {
    let cp = c as u32;
    (33..=47).contains(&cp)
        || (58..=64).contains(&cp)
        || (91..=96).contains(&cp)
        || (123..=126).contains(&cp)
        || (!c.is_alphanumeric() && !c.is_whitespace() && !c.is_control() && is_unicode_punct(c))
}

/// Unicode general category P* (the common blocks).
fn is_unicode_punct(c: char) -> bool {
    matches!(c as u32, 0x00A1 | 0x00A7 | 0x00AB | 0x00B6 | 0x00B7 | 0x00BB | 0x00BF
        | 0x2010..=0x2027 | 0x2030..=0x205E | 0x3001..=0x3003 | 0x3008..=0x3011
        | 0xFF01..=0xFF0F | 0xFF1A..=0xFF20 | 0xFF3B..=0xFF40 | 0xFF5B..=0xFF65)
}

fn split_punctuation(word: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for c in word.chars() {
        if is_punctuation(c) {
            if !cur.is_empty() {
                out.push(std::mem::take(&mut cur));
            }
            out.push(c.to_string());
        } else {
            cur.push(c);
        }
    }
    if !cur.is_empty() {
        out.push(cur);
    }
    out
}

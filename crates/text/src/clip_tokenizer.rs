//! CLIP's tokenizer: text cleaning, lower-casing, a regex split, byte-level BPE, start and end
//! tokens, context length 77.
//!
//! Cleaning follows OpenAI's `simple_tokenizer.py`: `ftfy.fix_text` then HTML unescaping (twice)
//! and whitespace collapsing. Of ftfy's repairs this reproduces what changes well-formed text —
//! NFC normalisation, straight quotes for curly ones, ligatures and full-width forms spelled
//! out — but not its mojibake repair of text decoded with the wrong encoding.

use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

use regex::Regex;
use unicode_normalization::UnicodeNormalization;

/// CLIP's context length.
pub const CONTEXT_LENGTH: usize = 77;

#[derive(Debug, thiserror::Error)]
pub enum TokenizerError {
    #[error("{path}: {reason}")]
    File { path: String, reason: String },
    #[error("text of {tokens} tokens exceeds the context length {limit}: {text:?}")]
    TooLong {
        text: String,
        tokens: usize,
        limit: usize,
    },
}

/// Byte-level BPE over CLIP's 49,408-token vocabulary.
#[derive(Debug, Clone)]
pub struct ClipTokenizer {
    encoder: HashMap<String, u32>,
    ranks: HashMap<(String, String), usize>,
    byte_encoder: [char; 256],
    pattern: Regex,
    pub sot: u32,
    pub eot: u32,
}

/// GPT-2's reversible map from bytes to printable characters, indexed by byte.
fn bytes_to_unicode() -> [char; 256] {
    let mut out = [' '; 256];
    for (b, c) in byte_order() {
        out[b as usize] = c;
    }
    out
}

/// The (byte, character) pairs in the order CLIP's vocabulary lists them: printable bytes
/// first, then the rest.
fn byte_order() -> Vec<(u32, char)> {
    let mut bs: Vec<u32> = (b'!' as u32..=b'~' as u32)
        .chain(0xA1..=0xAC)
        .chain(0xAE..=0xFF)
        .collect();
    let mut cs = bs.clone();
    let mut n = 0;
    for b in 0..256u32 {
        if !bs.contains(&b) {
            bs.push(b);
            cs.push(256 + n);
            n += 1;
        }
    }
    bs.into_iter()
        .zip(cs)
        .map(|(b, c)| (b, char::from_u32(c).expect("valid code point")))
        .collect()
}

impl ClipTokenizer {
    /// From OpenAI's `bpe_simple_vocab_16e6.txt.gz` (or the uncompressed `.txt`).
    pub fn from_openai_bpe(path: &Path) -> Result<Self, TokenizerError> {
        let err = |reason: String| TokenizerError::File {
            path: path.display().to_string(),
            reason,
        };
        let raw = std::fs::read(path).map_err(|e| err(e.to_string()))?;
        let text = if raw.starts_with(&[0x1f, 0x8b]) {
            let mut s = String::new();
            flate2::read::GzDecoder::new(raw.as_slice())
                .read_to_string(&mut s)
                .map_err(|e| err(format!("not a readable gzip file: {e}")))?;
            s
        } else {
            String::from_utf8(raw).map_err(|_| err("not UTF-8 text".into()))?
        };
        let lines: Vec<&str> = text.split('\n').collect();
        let n = 49152 - 256 - 2;
        if lines.len() < n + 1 {
            return Err(err(format!(
                "{} merge lines, CLIP's vocabulary has {n}",
                lines.len().saturating_sub(1)
            )));
        }
        let mut merges = Vec::with_capacity(n);
        for (i, l) in lines[1..=n].iter().enumerate() {
            let mut it = l.split(' ');
            match (it.next(), it.next(), it.next()) {
                (Some(a), Some(b), None) => merges.push((a.to_string(), b.to_string())),
                _ => return Err(err(format!("line {}: {l:?} is not a merge pair", i + 2))),
            }
        }
        let mut vocab: Vec<String> = byte_order()
            .into_iter()
            .map(|(_, c)| c.to_string())
            .collect();
        let with_end: Vec<String> = vocab.iter().map(|v| format!("{v}</w>")).collect();
        vocab.extend(with_end);
        vocab.extend(merges.iter().map(|(a, b)| format!("{a}{b}")));
        vocab.push("<|startoftext|>".into());
        vocab.push("<|endoftext|>".into());
        Self::new(
            vocab
                .into_iter()
                .enumerate()
                .map(|(i, v)| (v, i as u32))
                .collect(),
            merges,
        )
    }

    /// From a Hugging Face CLIP folder's `vocab.json` and `merges.txt`.
    pub fn from_hf_files(vocab: &Path, merges: &Path) -> Result<Self, TokenizerError> {
        let verr = |reason: String| TokenizerError::File {
            path: vocab.display().to_string(),
            reason,
        };
        let v: HashMap<String, u32> =
            serde_json::from_slice(&std::fs::read(vocab).map_err(|e| verr(e.to_string()))?)
                .map_err(|e| verr(format!("not a vocab.json: {e}")))?;
        let merr = |reason: String| TokenizerError::File {
            path: merges.display().to_string(),
            reason,
        };
        let text = std::fs::read_to_string(merges).map_err(|e| merr(e.to_string()))?;
        let mut m = Vec::new();
        for (i, l) in text.lines().enumerate() {
            if l.starts_with("#version") || l.trim().is_empty() {
                continue;
            }
            let mut it = l.split(' ');
            match (it.next(), it.next(), it.next()) {
                (Some(a), Some(b), None) => m.push((a.to_string(), b.to_string())),
                _ => return Err(merr(format!("line {}: {l:?} is not a merge pair", i + 1))),
            }
        }
        Self::new(v, m)
    }

    /// From a Hugging Face `tokenizer.json` with a BPE model (merges as `"a b"` strings or pairs).
    pub fn from_tokenizer_json(path: &Path) -> Result<Self, TokenizerError> {
        let err = |reason: String| TokenizerError::File {
            path: path.display().to_string(),
            reason,
        };
        let j = read_tokenizer_json(path, "BPE")?;
        let model = &j["model"];
        let vocab: HashMap<String, u32> = serde_json::from_value(model["vocab"].clone())
            .map_err(|e| err(format!("bad vocab: {e}")))?;
        let mut merges = Vec::new();
        for (i, m) in model["merges"]
            .as_array()
            .ok_or_else(|| err("no merges".into()))?
            .iter()
            .enumerate()
        {
            let pair = match m {
                serde_json::Value::String(s) => s
                    .split_once(' ')
                    .map(|(a, b)| (a.to_string(), b.to_string())),
                serde_json::Value::Array(a) if a.len() == 2 => Some((
                    a[0].as_str().unwrap_or("").to_string(),
                    a[1].as_str().unwrap_or("").to_string(),
                )),
                _ => None,
            };
            merges.push(pair.ok_or_else(|| err(format!("merge {i} is not a pair")))?);
        }
        Self::new(vocab, merges)
    }

    fn new(
        encoder: HashMap<String, u32>,
        merges: Vec<(String, String)>,
    ) -> Result<Self, TokenizerError> {
        let special = |t: &str| {
            encoder.get(t).copied().ok_or_else(|| TokenizerError::File {
                path: "vocabulary".into(),
                reason: format!("no {t} token"),
            })
        };
        let (sot, eot) = (special("<|startoftext|>")?, special("<|endoftext|>")?);
        Ok(Self {
            ranks: merges.into_iter().enumerate().map(|(i, m)| (m, i)).collect(),
            encoder,
            byte_encoder: bytes_to_unicode(),
            pattern: Regex::new(
                r"(?i)<\|startoftext\|>|<\|endoftext\|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|[^\s\p{L}\p{N}]+",
            )
            .expect("valid pattern"),
            sot,
            eot,
        })
    }

    pub fn vocab_size(&self) -> usize {
        self.encoder.len()
    }

    fn bpe(&self, token: &str) -> Vec<String> {
        let chars: Vec<char> = token.chars().collect();
        let mut word: Vec<String> = chars.iter().map(|c| c.to_string()).collect();
        if let Some(last) = word.last_mut() {
            last.push_str("</w>");
        }
        while word.len() > 1 {
            let best = (0..word.len() - 1)
                .filter_map(|i| {
                    self.ranks
                        .get(&(word[i].clone(), word[i + 1].clone()))
                        .map(|&r| (r, i))
                })
                .min();
            let Some((_, _)) = best else { break };
            let (a, b) = {
                let i = best.expect("some").1;
                (word[i].clone(), word[i + 1].clone())
            };
            let mut out = Vec::with_capacity(word.len());
            let mut i = 0;
            while i < word.len() {
                if i + 1 < word.len() && word[i] == a && word[i + 1] == b {
                    out.push(format!("{a}{b}"));
                    i += 2;
                } else {
                    out.push(word[i].clone());
                    i += 1;
                }
            }
            word = out;
        }
        word
    }

    /// Token ids of `text`, without start and end tokens.
    pub fn encode(&self, text: &str) -> Vec<u32> {
        let text = clean(text).to_lowercase();
        let mut ids = Vec::new();
        for m in self.pattern.find_iter(&text) {
            let mapped: String = m
                .as_str()
                .bytes()
                .map(|b| self.byte_encoder[b as usize])
                .collect();
            for piece in self.bpe(&mapped) {
                // Every byte-level piece is in the vocabulary; fall back to end-of-text if a
                // foreign vocabulary lacks one.
                ids.push(self.encoder.get(&piece).copied().unwrap_or(self.eot));
            }
        }
        ids
    }

    /// `[sot, …, eot]` padded with zeros to the context length, as `clip.tokenize` gives;
    /// an error when the text is too long (see [`Self::tokenize_truncate`]).
    pub fn tokenize(&self, text: &str) -> Result<Vec<u32>, TokenizerError> {
        let ids = self.encode(text);
        if ids.len() + 2 > CONTEXT_LENGTH {
            return Err(TokenizerError::TooLong {
                text: text.to_string(),
                tokens: ids.len() + 2,
                limit: CONTEXT_LENGTH,
            });
        }
        Ok(self.frame(ids))
    }

    /// Like [`Self::tokenize`], but cuts long text to fit, keeping the end token last
    /// (`clip.tokenize(..., truncate=True)`).
    pub fn tokenize_truncate(&self, text: &str) -> Vec<u32> {
        let mut ids = self.encode(text);
        ids.truncate(CONTEXT_LENGTH - 2);
        self.frame(ids)
    }

    fn frame(&self, ids: Vec<u32>) -> Vec<u32> {
        let mut out = Vec::with_capacity(CONTEXT_LENGTH);
        out.push(self.sot);
        out.extend(ids);
        out.push(self.eot);
        out.resize(CONTEXT_LENGTH, 0);
        out
    }
}

/// Reads a Hugging Face `tokenizer.json` and checks its model type (`BPE`, `WordPiece`, …).
pub(crate) fn read_tokenizer_json(
    path: &Path,
    kind: &str,
) -> Result<serde_json::Value, TokenizerError> {
    let err = |reason: String| TokenizerError::File {
        path: path.display().to_string(),
        reason,
    };
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(path).map_err(|e| err(e.to_string()))?)
            .map_err(|e| err(format!("not JSON: {e}")))?;
    if j["model"]["type"] != kind {
        return Err(err(format!(
            "model type {} is not {kind}",
            j["model"]["type"]
        )));
    }
    Ok(j)
}

/// ftfy's repairs of well-formed text, HTML unescaping (twice) and whitespace collapsing.
pub fn clean(text: &str) -> String {
    let fixed: String = text
        .nfc()
        .flat_map(|c| {
            let s: &str = match c {
                '\u{2018}' | '\u{2019}' | '\u{201A}' | '\u{201B}' => "'",
                '\u{201C}' | '\u{201D}' | '\u{201E}' | '\u{201F}' => "\"",
                '\u{FB00}' => "ff",
                '\u{FB01}' => "fi",
                '\u{FB02}' => "fl",
                '\u{FB03}' => "ffi",
                '\u{FB04}' => "ffl",
                '\u{FB05}' | '\u{FB06}' => "st",
                '\u{3000}' => " ",
                c @ '\u{FF01}'..='\u{FF5E}' => {
                    return vec![char::from_u32(c as u32 - 0xFF01 + 0x21).unwrap_or(c)];
                }
                c => return vec![c],
            };
            s.chars().collect::<Vec<_>>()
        })
        .collect();
    let unescaped = html_unescape(&html_unescape(&fixed));
    unescaped.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// The HTML entities that occur in captions: named basics and numeric references.
fn html_unescape(s: &str) -> String {
    if !s.contains('&') {
        return s.to_string();
    }
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(p) = rest.find('&') {
        out.push_str(&rest[..p]);
        rest = &rest[p..];
        let end = rest.find(';').filter(|&e| e <= 10);
        let replaced = end.and_then(|e| {
            let name = &rest[1..e];
            let c = match name {
                "amp" => Some('&'),
                "lt" => Some('<'),
                "gt" => Some('>'),
                "quot" => Some('"'),
                "apos" => Some('\''),
                "nbsp" => Some('\u{a0}'),
                _ if name.starts_with("#x") || name.starts_with("#X") => {
                    u32::from_str_radix(&name[2..], 16)
                        .ok()
                        .and_then(char::from_u32)
                }
                _ if name.starts_with('#') => name[1..].parse().ok().and_then(char::from_u32),
                _ => None,
            };
            c.map(|c| (c, e))
        });
        match replaced {
            Some((c, e)) => {
                out.push(c);
                rest = &rest[e + 1..];
            }
            None => {
                out.push('&');
                rest = &rest[1..];
            }
        }
    }
    out.push_str(rest);
    out
}

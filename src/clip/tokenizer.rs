//! The shipped model's tokenizer: a word-level vocabulary of the phrase
//! corpus in `tokenizer.json` form (lower-casing, whitespace/punctuation
//! pre-tokenizer, `<|startoftext|> … <|endoftext|>` template). Ids: `<pad>`
//! 0, `<unk>` 1, [`SOT`] 2, the corpus words in sorted order, and [`EOT`]
//! last — the highest id, because candle pools the text tower at the
//! argmax of the ids.

use super::{EOT, SOT};
use serde_json::{Value, json};
use std::collections::BTreeSet;

/// The words of a corpus as the tokenizer splits them (lower case,
/// alphanumeric runs and single punctuation marks).
pub fn words(corpus: &[&str]) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    for text in corpus {
        let lower = text.to_lowercase();
        let mut word = String::new();
        for ch in lower.chars() {
            if ch.is_alphanumeric() || ch == '_' {
                word.push(ch);
            } else {
                if !word.is_empty() {
                    out.insert(std::mem::take(&mut word));
                }
                if !ch.is_whitespace() {
                    out.insert(ch.to_string());
                }
            }
        }
        if !word.is_empty() {
            out.insert(word);
        }
    }
    out
}

/// `tokenizer.json` text of a word-level tokenizer over `corpus`.
pub fn word_level_json(corpus: &[&str]) -> String {
    let mut vocab = serde_json::Map::new();
    vocab.insert("<pad>".into(), json!(0));
    vocab.insert("<unk>".into(), json!(1));
    vocab.insert(SOT.into(), json!(2));
    let mut next = 3u32;
    for w in words(corpus) {
        vocab.insert(w, json!(next));
        next += 1;
    }
    let eot = next;
    vocab.insert(EOT.into(), json!(eot));
    let added = |id: u32, content: &str| {
        json!({"id": id, "content": content, "single_word": false, "lstrip": false, "rstrip": false,
               "normalized": false, "special": true})
    };
    let special = |id: u32, content: &str| json!({"id": content, "ids": [id], "tokens": [content]});
    let tok: Value = json!({
        "version": "1.0",
        "truncation": null,
        "padding": null,
        "added_tokens": [added(0, "<pad>"), added(1, "<unk>"), added(2, SOT), added(eot, EOT)],
        "normalizer": {"type": "Lowercase"},
        "pre_tokenizer": {"type": "Whitespace"},
        "post_processor": {
            "type": "TemplateProcessing",
            "single": [
                {"SpecialToken": {"id": SOT, "type_id": 0}},
                {"Sequence": {"id": "A", "type_id": 0}},
                {"SpecialToken": {"id": EOT, "type_id": 0}}
            ],
            "pair": [
                {"SpecialToken": {"id": SOT, "type_id": 0}},
                {"Sequence": {"id": "A", "type_id": 0}},
                {"Sequence": {"id": "B", "type_id": 1}},
                {"SpecialToken": {"id": EOT, "type_id": 1}}
            ],
            "special_tokens": {SOT: special(2, SOT), EOT: special(eot, EOT)}
        },
        "decoder": null,
        "model": {"type": "WordLevel", "vocab": Value::Object(vocab), "unk_token": "<unk>"}
    });
    serde_json::to_string_pretty(&tok).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn end_of_text_has_the_highest_id_and_ends_every_encoding() {
        let json = word_level_json(&["Circle the fountain.", "follow the shoreline", "zebra crossing"]);
        let (tok, eot) = crate::clip::load_tokenizer("t.json", &json).unwrap();
        let max = tok.get_vocab(true).values().copied().max().unwrap();
        assert_eq!(eot, max);
        let enc = tok.encode("circle the FOUNTAIN", true).unwrap();
        let ids = enc.get_ids();
        assert_eq!(ids.first(), tok.token_to_id(SOT).as_ref());
        assert_eq!(ids.last(), Some(&eot));
        assert!(!ids.contains(&1), "every word is known: {ids:?}");
        // the argmax of the ids is the end-of-text position
        let argmax = ids.iter().enumerate().max_by_key(|(_, v)| **v).unwrap().0;
        assert_eq!(argmax, ids.len() - 1);
        // an unknown word maps to <unk>
        assert!(tok.encode("circle the moon", true).unwrap().get_ids().contains(&1));
    }

    #[test]
    fn a_tokenizer_whose_end_token_is_not_last_is_refused() {
        let json = word_level_json(&["a b"]);
        assert!(json.contains("\"b\": 4"), "{json}");
        let json = json.replace("\"b\": 4", "\"b\": 9");
        let err = crate::clip::load_tokenizer("t.json", &json).unwrap_err().to_string();
        assert!(err.contains("highest id"), "{err}");
    }
}

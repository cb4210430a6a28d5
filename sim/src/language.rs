//! Instructions from the 9-word vocabulary (spec §3, §5): the action alone where one object is
//! present, "<action> the <object>" with distractors.

use crate::scene::Scene;

/// Token id = index; `<pad>` is 0.
pub const VOCAB: [&str; 10] = [
    "<pad>", "move", "left", "right", "lift", "reach", "the", "lemon", "apple", "soap",
];
/// Longest instruction ("move left the soap").
pub const MAX_SENTENCE_LEN: usize = 4;

/// The instruction's words for `scene`; empty for tasks without language.
pub fn instruction(scene: &Scene) -> Vec<&'static str> {
    let action = scene.task.words();
    if action.is_empty() {
        return Vec::new();
    }
    let mut words = action.to_vec();
    if scene.objects.len() > 1 {
        words.push("the");
        words.push(scene.objects[scene.target].kind.word());
    }
    words
}

/// Token id of `word`, if it is in the vocabulary.
pub fn token_id(word: &str) -> Option<u32> {
    VOCAB.iter().position(|w| *w == word).map(|i| i as u32)
}

/// The instruction's token ids (no padding).
pub fn tokens(scene: &Scene) -> Vec<u32> {
    instruction(scene)
        .into_iter()
        .map(|w| token_id(w).expect("instruction words are in the vocabulary"))
        .collect()
}

/// Words of token ids; ids outside the vocabulary are named in the error.
pub fn words(tokens: &[u32]) -> Result<Vec<&'static str>, String> {
    tokens
        .iter()
        .map(|&t| {
            VOCAB.get(t as usize).copied().ok_or(format!(
                "token id {t} is outside the {}-word vocabulary",
                VOCAB.len()
            ))
        })
        .collect()
}

//! A person at a terminal as the teacher.

use std::collections::HashMap;
use std::io::{BufRead, Write};

use crate::learner::{ConceptId, Judgment, Memory, Teacher};

/// Asks a person, on the terminal, whether the robot's guess means the same as their demonstration.
pub struct TerminalTeacher<R, W> {
    input: R,
    output: W,
    names: HashMap<ConceptId, String>,
}

impl<R: BufRead, W: Write> TerminalTeacher<R, W> {
    /// Reads answers from `input`, asks on `output`; knows the concepts of `memory` by name.
    pub fn new(input: R, output: W, memory: &Memory) -> Self {
        let names = memory
            .concepts
            .iter()
            .map(|c| (c.id, c.name.clone()))
            .collect();
        TerminalTeacher {
            input,
            output,
            names,
        }
    }

    fn ask(&mut self, question: &str) -> String {
        let _ = write!(self.output, "{question} ");
        let _ = self.output.flush();
        let mut line = String::new();
        // End of input counts as an empty answer.
        let _ = self.input.read_line(&mut line);
        line.trim().to_string()
    }
}

impl<R: BufRead, W: Write> Teacher for TerminalTeacher<R, W> {
    fn judge(&mut self, concept: ConceptId) -> Judgment {
        let name = self
            .names
            .get(&concept)
            .cloned()
            .unwrap_or_else(|| format!("concept {concept}"));
        loop {
            match self.ask(&format!("The robot guessed {name:?}. Does it mean the same as your demonstration? [y/n]")).to_lowercase().as_str() {
                "y" | "yes" => return Judgment::Reward,
                "n" | "no" => return Judgment::Punish,
                "" => return Judgment::Punish,
                _ => continue,
            }
        }
    }

    fn is_new_concept(&mut self) -> bool {
        loop {
            match self
                .ask("The robot knows none of its concepts in your demonstration. Is it a new concept? [y/n]")
                .to_lowercase()
                .as_str()
            {
                "y" | "yes" => return true,
                // No (or nothing): the robot guesses as it would without rejection.
                "n" | "no" | "" => return false,
                _ => continue,
            }
        }
    }

    fn name_new_concept(&mut self, concept: ConceptId) -> String {
        let default = format!("concept-{concept}");
        let answer = self.ask(&format!(
            "A new concept. What does your demonstration mean? [{default}]"
        ));
        let name = if answer.is_empty() { default } else { answer };
        self.names.insert(concept, name.clone());
        name
    }
}

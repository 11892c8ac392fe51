//! The protocol: its parameters, its units of work in sequence, and the structure around them
//! (blocks that may run several times or not at all, `repeat`, `if`/`else`, small statements).

use super::{BaseAt, Gen, Model};
use std::collections::BTreeSet;

impl Gen {
    pub(super) fn protocol(&mut self) -> String {
        if self.rng.chance(0.5) {
            self.params.push(("n", "count = 2"));
        }
        if self.rng.chance(0.3) {
            self.params.push(("settle", "duration = 1 s"));
        }
        for arm in self.cell.arms.clone() {
            self.model.holds.insert(arm.name.clone(), None);
        }
        let wrap = self.rng.chance(0.25);
        if wrap {
            self.open("repeat 1");
        }
        // Every unit writes a line or more nearly always; the count only bounds a cell in which
        // few units apply.
        for _ in 0..500 {
            if self.budget == 0 {
                break;
            }
            self.unit(0);
        }
        if wrap {
            self.close(" recover {");
            self.indent += 1;
            self.line("log \"the run stopped\"");
            self.close("");
        }
        let params: Vec<String> = self.params.iter().map(|(n, t)| format!("{n}: {t}")).collect();
        let mut text = format!("protocol run({}) {{\n", params.join(", "));
        for line in &self.lines {
            text.push_str(line);
            text.push('\n');
        }
        text.push_str("}\n");
        text
    }

    /// One unit of work, which leaves what the arms hold and the instruments as it found them.
    pub(super) fn unit(&mut self, depth: usize) {
        let roll = self.rng.below(100);
        match roll {
            0..=17 => self.transfer(depth),
            18..=37 => self.cycle(),
            38..=47 => self.station_move(),
            48..=59 => self.misc(),
            60..=67 if depth < 3 => self.repeat(depth),
            68..=74 if depth < 3 => self.for_stations(),
            75..=82 if depth < 3 => self.branch(depth),
            83..=87 => self.grip_release(),
            88..=92 => self.scan(),
            93..=96 => self.world_move(),
            _ => self.misc(),
        }
    }

    /// A block that may run several times or not at all: what it relies on, it establishes.
    pub(super) fn block(&mut self, depth: usize) {
        let before = self.model.clone();
        self.model.base = BaseAt::Unknown;
        self.model.fresh.clear();
        let n = 1 + self.rng.below(3);
        let budget = self.budget;
        self.budget = n.min(budget.max(1));
        for _ in 0..n {
            if self.budget == 0 {
                break;
            }
            self.unit(depth + 1);
        }
        self.budget = budget.saturating_sub(n);
        // Afterwards: where the base is and what is fresh may differ by path.
        self.model = Model { base: BaseAt::Unknown, fresh: BTreeSet::new(), holds: before.holds };
    }

    pub(super) fn repeat(&mut self, depth: usize) {
        let count = match self.rng.below(4) {
            0 if self.params.iter().any(|(n, _)| *n == "n") => "n".to_string(),
            _ => (1 + self.rng.below(3)).to_string(),
        };
        let count = if self.mistake() { ["n + 1 s", "0 - 1", "2.5"][self.rng.below(3)].to_string() } else { count };
        self.open(format!("repeat {count}"));
        self.block(depth);
        if self.rng.chance(0.3) {
            self.close(" recover {");
            self.indent += 1;
            self.line("log \"recovered\"");
            self.close("");
        } else {
            self.close("");
        }
    }

    pub(super) fn branch(&mut self, depth: usize) {
        let mut conditions = vec!["true".to_string(), "false".to_string(), "1 < 2".to_string(), "2 mm > 1 mm".to_string()];
        if self.params.iter().any(|(n, _)| *n == "n") {
            conditions.push("n > 1".to_string());
            conditions.push("n == 2 and true".to_string());
        }
        if self.params.iter().any(|(n, _)| *n == "settle") {
            conditions.push("settle < 2 s".to_string());
        }
        let mut cond = self.rng.pick(&conditions).cloned().unwrap_or_else(|| "true".to_string());
        if self.mistake() {
            cond = ["1 mm < 2 s", "\"yes\"", "3"][self.rng.below(3)].to_string();
        }
        self.open(format!("if {cond}"));
        self.block(depth);
        if self.rng.chance(0.6) {
            self.close(" else {");
            self.indent += 1;
            self.block(depth);
            self.close("");
        } else {
            self.close("");
        }
    }

    pub(super) fn misc(&mut self) {
        match self.rng.below(5) {
            0 => {
                let d = if self.params.iter().any(|(n, _)| *n == "settle") && self.rng.chance(0.5) {
                    "settle + 500 ms".to_string()
                } else {
                    ["1 s", "500 ms", "2 min", "0 s"][self.rng.below(4)].to_string()
                };
                let d = if self.mistake() { ["5 mm", "-1 s", "3", "10000 h"][self.rng.below(4)].to_string() } else { d };
                self.line(format!("wait {d}"));
            }
            1 => {
                let n = self.rng.below(10);
                self.line(format!("log \"step\", {n}"));
            }
            2 => {
                self.next_var += 1;
                let v = self.next_var;
                let value = if self.mistake() { "2 mm + 3 s".to_string() } else { format!("{} mm + {} cm", v, v % 3) };
                self.line(format!("let l{v} = {value}"));
                self.line(format!("log \"length\", l{v}"));
            }
            3 => {
                let cond = if self.mistake() { "1 mm < 2 s" } else { "1 < 2" };
                self.line(format!("assert {cond}, \"arithmetic\""));
            }
            _ => self.world_move(),
        }
    }
}

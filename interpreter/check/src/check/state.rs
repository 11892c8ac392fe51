//! The checker's abstract state: what may be true at one point of a protocol.
//!
//! Each part is a set of possibilities, so that joining two paths is a union and a loop reaches a
//! fixed point: what each gripper may hold, what state each instrument may be in, whether each
//! station's frames are unknown, fresh or stale, and at which dock the base may be. Every set
//! grows as it needs to ([`Bits`]), so the checker tells apart as many items, stations and docks
//! as a protocol has: it never runs out of bits and never merges two facts to save room.
//!
//! Each part also has an "unknown" possibility: an earlier statement named something that does
//! not exist (already reported), so what it did is unknown. A check whose subject may be unknown
//! says nothing, so that one mistake is one message and never a cascade.

use std::fmt;

/// A growable set of small numbers. Two sets are equal when they hold the same numbers,
/// however many words each has grown to.
#[derive(Clone, Default)]
pub struct Bits {
    words: Vec<u64>,
}

impl Bits {
    pub fn single(bit: usize) -> Bits {
        let mut bits = Bits::default();
        bits.insert(bit);
        bits
    }

    pub fn insert(&mut self, bit: usize) {
        let word = bit / 64;
        if self.words.len() <= word {
            self.words.resize(word + 1, 0);
        }
        self.words[word] |= 1 << (bit % 64);
    }

    pub fn contains(&self, bit: usize) -> bool {
        self.words.get(bit / 64).is_some_and(|w| w & (1 << (bit % 64)) != 0)
    }

    pub fn union_with(&mut self, other: &Bits) {
        if self.words.len() < other.words.len() {
            self.words.resize(other.words.len(), 0);
        }
        for (a, b) in self.words.iter_mut().zip(&other.words) {
            *a |= b;
        }
    }

    pub fn is_empty(&self) -> bool {
        self.words.iter().all(|w| *w == 0)
    }

    /// The numbers in the set, in order.
    pub fn iter(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(i, w)| (0..64).filter(move |b| w & (1 << b) != 0).map(move |b| i * 64 + b))
    }

    /// How many numbers the set holds.
    pub fn len(&self) -> usize {
        self.words.iter().map(|w| w.count_ones() as usize).sum()
    }
}

impl PartialEq for Bits {
    fn eq(&self, other: &Bits) -> bool {
        let n = self.words.len().max(other.words.len());
        (0..n).all(|i| self.words.get(i).copied().unwrap_or(0) == other.words.get(i).copied().unwrap_or(0))
    }
}

impl Eq for Bits {}

impl fmt::Debug for Bits {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_set().entries(self.iter()).finish()
    }
}

// What a gripper may hold: these, then one number per item name (see `Checker::items`).
pub const HOLD_EMPTY: usize = 0;
/// Gripped without a name (`grip with r`).
pub const HOLD_SOMETHING: usize = 1;
/// Unknown after an earlier mistake.
pub const HOLD_UNKNOWN: usize = 2;
pub const FIRST_ITEM: usize = 3;

// Instrument states, as bits of a byte.
pub const IDLE: u8 = 1;
pub const RECEIVING: u8 = 2;
pub const LOADED: u8 = 4;
pub const DONE: u8 = 8;
pub const GIVING: u8 = 16;
pub const INSTRUMENT_UNKNOWN: u8 = 128;

// Localization states, as bits of a byte.
pub const UNLOCALIZED: u8 = 1;
pub const FRESH: u8 = 2;
pub const STALE: u8 = 4;
pub const LOCALIZATION_UNKNOWN: u8 = 128;

// Where the base may be: these, then one number per dock (see `State::docks`).
pub const NOT_DOCKED: usize = 0;
pub const BASE_UNKNOWN: usize = 1;
pub const FIRST_DOCK: usize = 2;

/// The abstract state at one point of a protocol.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct State {
    /// Per arm.
    holds: Vec<Bits>,
    /// Per station.
    instruments: Vec<u8>,
    /// Per station.
    localized: Vec<u8>,
    /// Per station: how its latest localization may have been made (numbers of
    /// `Checker::ways`), for the prediction of a placement there.
    ways: Vec<Bits>,
    base: Bits,
}

impl State {
    pub fn initial(arms: usize, stations: usize) -> State {
        State {
            holds: vec![Bits::single(HOLD_EMPTY); arms],
            instruments: vec![IDLE; stations],
            localized: vec![UNLOCALIZED; stations],
            ways: vec![Bits::default(); stations],
            base: Bits::single(NOT_DOCKED),
        }
    }

    /// No state at all: the path ended (`abort`). The join's unit, and no check finds anything
    /// wrong in it, since every check looks for a possibility that is wrong.
    pub fn unreachable(&self) -> State {
        State {
            holds: vec![Bits::default(); self.holds.len()],
            instruments: vec![0; self.instruments.len()],
            localized: vec![0; self.localized.len()],
            ways: vec![Bits::default(); self.ways.len()],
            base: Bits::default(),
        }
    }

    /// Whether no run reaches here. The base is somewhere on every path that does.
    pub fn is_unreachable(&self) -> bool {
        self.base.is_empty()
    }

    pub fn join(&self, other: &State) -> State {
        let mut out = self.clone();
        out.join_with(other);
        out
    }

    pub fn join_with(&mut self, other: &State) {
        for (a, b) in self.holds.iter_mut().zip(&other.holds) {
            a.union_with(b);
        }
        for (a, b) in self.instruments.iter_mut().zip(&other.instruments) {
            *a |= b;
        }
        for (a, b) in self.localized.iter_mut().zip(&other.localized) {
            *a |= b;
        }
        for (a, b) in self.ways.iter_mut().zip(&other.ways) {
            a.union_with(b);
        }
        self.base.union_with(&other.base);
    }

    pub fn holds(&self, arm: usize) -> &Bits {
        &self.holds[arm]
    }

    pub fn set_holds(&mut self, arm: usize, holds: Bits) {
        self.holds[arm] = holds;
    }

    pub fn instrument(&self, station: usize) -> u8 {
        self.instruments[station]
    }

    pub fn set_instrument(&mut self, station: usize, bits: u8) {
        self.instruments[station] = bits;
    }

    pub fn localized(&self, station: usize) -> u8 {
        self.localized[station]
    }

    pub fn set_localized(&mut self, station: usize, bits: u8) {
        self.localized[station] = bits;
    }

    /// How the station's latest localization may have been made.
    pub fn ways(&self, station: usize) -> &Bits {
        &self.ways[station]
    }

    /// The station was just localized this way (`None`: in a way that cannot be predicted).
    pub fn set_way(&mut self, station: usize, way: Option<usize>) {
        self.ways[station] = way.map(Bits::single).unwrap_or_default();
    }

    /// The base moved: every fresh localization is stale now.
    pub fn stale_all(&mut self) {
        for bits in &mut self.localized {
            if *bits & FRESH != 0 {
                *bits = (*bits & !FRESH) | STALE;
            }
        }
    }

    /// Where the base may be: `NOT_DOCKED`, `BASE_UNKNOWN` or `FIRST_DOCK + dock`.
    pub fn base(&self) -> &Bits {
        &self.base
    }

    pub fn set_base(&mut self, at: usize) {
        self.base = Bits::single(at);
    }

    // An earlier statement named something that does not exist (already reported), so what it
    // did is unknown: each of these adds "unknown" to what it may have changed, and every later
    // check of that keeps quiet. Nothing else is touched, so unrelated mistakes are still found.

    /// Any arm may now hold anything, or nothing.
    pub fn forget_holds(&mut self) {
        for holds in &mut self.holds {
            holds.insert(HOLD_UNKNOWN);
        }
    }

    /// One instrument's state is unknown.
    pub fn forget_instrument(&mut self, station: usize) {
        self.instruments[station] |= INSTRUMENT_UNKNOWN;
    }

    /// Every instrument's state is unknown.
    pub fn forget_instruments(&mut self) {
        for bits in &mut self.instruments {
            *bits |= INSTRUMENT_UNKNOWN;
        }
    }

    /// Any station may have been localized.
    pub fn forget_localizations(&mut self) {
        for bits in &mut self.localized {
            *bits |= LOCALIZATION_UNKNOWN;
        }
    }

    /// The base may be anywhere.
    pub fn forget_base(&mut self) {
        self.base.insert(BASE_UNKNOWN);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sets_grow_past_any_word_and_compare_by_content() {
        let mut a = Bits::single(3);
        a.insert(200);
        a.insert(64);
        assert!(a.contains(200) && a.contains(64) && a.contains(3) && !a.contains(63));
        assert_eq!(a.iter().collect::<Vec<_>>(), vec![3, 64, 200]);
        assert_eq!(a.len(), 3);
        // A set that grew and one that did not are equal when they hold the same numbers.
        let mut b = Bits::single(3);
        b.insert(64);
        b.insert(200);
        assert_eq!(a, b);
        let mut c = Bits::single(3);
        c.insert(1000);
        assert_ne!(a, c);
        let mut d = Bits::single(3);
        d.union_with(&Bits::default());
        assert_eq!(d, Bits::single(3));
    }

    #[test]
    fn joins_are_unions_of_every_part() {
        let mut a = State::initial(1, 2);
        let mut b = a.clone();
        b.set_holds(0, Bits::single(FIRST_ITEM + 70));
        b.set_instrument(1, LOADED);
        b.set_base(FIRST_DOCK + 100);
        a.join_with(&b);
        assert!(a.holds(0).contains(HOLD_EMPTY) && a.holds(0).contains(FIRST_ITEM + 70));
        assert_eq!(a.instrument(1), IDLE | LOADED);
        assert!(a.base().contains(NOT_DOCKED) && a.base().contains(FIRST_DOCK + 100));
    }
}

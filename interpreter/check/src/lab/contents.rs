//! A declaration's block once checked against its schema: each field's value, typed.

use crate::model::{self, Capture, Frame, Pose, Tolerance};
use crate::units::Quantity;
use labflow_cell::units::{Degrees, Millimetres, Unit};
use labflow_grammar::ast::{self, KeyKind};
use labflow_grammar::Span;
use std::collections::HashMap;

/// A field's value once checked against its [`FieldTy`].
#[derive(Clone, Debug)]
pub(super) enum FieldValue {
    /// A quantity as the checker computed it; it becomes a unit type only through
    /// [`Quantity::to`], which names the unit.
    Quantity(Quantity),
    Count(u64),
    Text(String),
    Pose(Pose),
    Pair(Quantity, Quantity),
    Resolution(u32, u32),
    Points(Vec<[f64; 3]>),
    Tolerance(Millimetres, Option<Degrees>),
    Capture(Millimetres, Option<Degrees>),
    Ref(String),
    RefList(Vec<String>),
    Frame(Frame),
    Marker(model::FiducialMarker),
    Tool(model::Tool),
    Gripper(model::Gripper),
    CountOf(u32, String),
}

/// The checked contents of one block.
#[derive(Default)]
pub(super) struct Contents<'d> {
    pub(super) fields: HashMap<&'static str, (FieldValue, Span)>,
    /// Fields written, valid or not (an invalid one is reported once, never as missing too).
    pub(super) present: Vec<String>,
    pub(super) entries: Vec<(KeyKind, Span, Pose)>,
    pub(super) subs: Vec<&'d ast::SubBlock>,
    pub(super) actions: Vec<&'d ast::Action>,
}

impl Contents<'_> {
    /// A quantity field in the unit `U`. The schema gives each field its dimension, so a unit of
    /// another dimension is a mistake in this file, caught by the tests of every field kind.
    pub(super) fn quantity<U: Unit>(&self, name: &str) -> Option<U> {
        match self.fields.get(name) {
            Some((FieldValue::Quantity(q), _)) => {
                let value = q.to::<U>();
                debug_assert!(value.is_some(), "`{name}` is read in {}, which is not its dimension", U::SYMBOL);
                value
            }
            _ => None,
        }
    }

    pub(super) fn pair<U: Unit>(&self, name: &str) -> Option<(U, U)> {
        match self.fields.get(name) {
            Some((FieldValue::Pair(a, b), _)) => Some((a.to::<U>()?, b.to::<U>()?)),
            _ => None,
        }
    }
    pub(super) fn count(&self, name: &str) -> Option<u64> {
        match self.fields.get(name) {
            Some((FieldValue::Count(v), _)) => Some(*v),
            _ => None,
        }
    }
    pub(super) fn text(&self, name: &str) -> Option<String> {
        match self.fields.get(name) {
            Some((FieldValue::Text(v), _)) => Some(v.clone()),
            _ => None,
        }
    }
    pub(super) fn pose(&self, name: &str) -> Option<Pose> {
        match self.fields.get(name) {
            Some((FieldValue::Pose(v), _)) => Some(v.clone()),
            _ => None,
        }
    }
    pub(super) fn reference(&self, name: &str) -> Option<String> {
        match self.fields.get(name) {
            Some((FieldValue::Ref(v), _)) => Some(v.clone()),
            _ => None,
        }
    }
    pub(super) fn frame(&self, name: &str) -> Option<Frame> {
        match self.fields.get(name) {
            Some((FieldValue::Frame(v), _)) => Some(v.clone()),
            _ => None,
        }
    }
    pub(super) fn tolerance(&self, name: &str) -> Option<Tolerance> {
        match self.fields.get(name) {
            Some((FieldValue::Tolerance(position, angle), _)) => Some(Tolerance { position: *position, angle: *angle }),
            _ => None,
        }
    }
    pub(super) fn capture(&self, name: &str) -> Option<Capture> {
        match self.fields.get(name) {
            Some((FieldValue::Capture(lateral, angle), _)) => Some(Capture { lateral: *lateral, angle: *angle }),
            _ => None,
        }
    }
    pub(super) fn span(&self, name: &str) -> Option<Span> {
        self.fields.get(name).map(|(_, s)| *s)
    }
}

//! Line numbers for a DBC that `can-dbc` has accepted.
//!
//! `can-dbc` turns the text into values and forgets where they came from, so an error
//! found afterwards (a signal that does not fit, an id out of range, a comment about a
//! signal that does not exist) could not say on which line it is. This module walks the
//! same pest grammar (`can-dbc-pest`, the grammar `can-dbc` itself uses) a second time
//! and keeps the positions: of every message, every signal, and every statement that
//! refers to a message or a signal by id and name. It also locates the statement behind
//! a conversion error of `can-dbc` that carries no position.

use can_dbc_pest::{DbcParser, Pair, Parser as _, Rule};

use super::error::Position;

/// Where a `BO_` statement and its signals are.
#[derive(Debug, Clone)]
pub(crate) struct MessageSource {
    /// The id as written (decimal, with bit 31 for extended ids).
    pub id_text: String,
    /// Position of the `BO_` keyword.
    pub pos: Position,
    /// Signal name and position of the name, in order.
    pub signals: Vec<(String, Position)>,
}

/// A statement that names a message by id, and maybe one of its signals.
#[derive(Debug, Clone)]
pub(crate) struct Reference {
    /// What kind of statement, for the error message (`CM_ SG_`, `BA_`, ...).
    pub what: &'static str,
    /// The id as written.
    pub id_text: String,
    /// The signal named, if any.
    pub signal: Option<String>,
    /// Position of the statement.
    pub pos: Position,
}

/// Positions of everything the loader validates.
#[derive(Debug, Clone, Default)]
pub(crate) struct SourceMap {
    /// Messages in file order (the order of `can_dbc::Dbc::messages`).
    pub messages: Vec<MessageSource>,
    /// Statements referring to messages and signals.
    pub references: Vec<Reference>,
}

fn pos(pair: &Pair<'_, Rule>) -> Position {
    let (line, column) = pair.line_col();
    Position { line, column }
}

/// Walks the grammar. Returns `None` if the text does not parse (the caller has
/// already reported the syntax error through `can-dbc` then).
pub(crate) fn build(text: &str) -> Option<SourceMap> {
    let mut map = SourceMap::default();
    let file = DbcParser::parse(Rule::file, text).ok()?.next()?;
    for stmt in file.into_inner() {
        match stmt.as_rule() {
            Rule::message => map.messages.push(message(stmt)),
            Rule::comment => {
                let p = pos(&stmt);
                if let Some(inner) = stmt.into_inner().next() {
                    let what = match inner.as_rule() {
                        Rule::comment_signal => "CM_ SG_",
                        Rule::comment_message | Rule::comment_message_implicit => "CM_ BO_",
                        _ => continue,
                    };
                    map.references.extend(reference(what, inner, p));
                }
            }
            Rule::attr_value => {
                let p = pos(&stmt);
                for inner in stmt.into_inner() {
                    match inner.as_rule() {
                        Rule::msg_var_val => map.references.extend(reference("BA_ BO_", inner, p)),
                        Rule::signal_var => map.references.extend(reference("BA_ SG_", inner, p)),
                        _ => {}
                    }
                }
            }
            Rule::value_table_def => {
                let p = pos(&stmt);
                map.references.extend(reference("VAL_", stmt, p));
            }
            Rule::message_transmitter => {
                let p = pos(&stmt);
                map.references.extend(reference("BO_TX_BU_", stmt, p));
            }
            Rule::signal_value_type => {
                let p = pos(&stmt);
                map.references.extend(reference("SIG_VALTYPE_", stmt, p));
            }
            _ => {}
        }
    }
    Some(map)
}

fn message(stmt: Pair<'_, Rule>) -> MessageSource {
    let p = pos(&stmt);
    let mut id_text = String::new();
    let mut signals = Vec::new();
    for inner in stmt.into_inner() {
        match inner.as_rule() {
            Rule::msg_var => {
                if let Some(id) = inner.into_inner().find(|x| x.as_rule() == Rule::message_id) {
                    id_text = id.as_str().to_string();
                }
            }
            Rule::signal => {
                if let Some(name) = inner
                    .into_inner()
                    .find(|x| x.as_rule() == Rule::signal_name)
                {
                    signals.push((name.as_str().to_string(), pos(&name)));
                }
            }
            _ => {}
        }
    }
    MessageSource {
        id_text,
        pos: p,
        signals,
    }
}

/// The first `message_id` among the children, and the signal name after it.
fn reference(what: &'static str, pair: Pair<'_, Rule>, pos: Position) -> Option<Reference> {
    let mut id_text = None;
    let mut signal = None;
    for inner in pair.into_inner() {
        match inner.as_rule() {
            Rule::message_id if id_text.is_none() => id_text = Some(inner.as_str().to_string()),
            Rule::signal_name | Rule::ident if id_text.is_some() && signal.is_none() => {
                signal = Some(inner.as_str().to_string());
            }
            _ => {}
        }
    }
    Some(Reference {
        what,
        id_text: id_text?,
        signal,
        pos,
    })
}

/// For a `can-dbc` error without a position: converts each top-level statement on its
/// own and returns the position of the first one that fails, with its error text.
pub(crate) fn locate_conversion_error(text: &str) -> Option<(Position, String)> {
    let file = DbcParser::parse(Rule::file, text).ok()?.next()?;
    for stmt in file.into_inner() {
        if stmt.as_rule() == Rule::EOI {
            continue;
        }
        let mut snippet = stmt.as_str().to_string();
        if !snippet.ends_with('\n') {
            snippet.push('\n');
        }
        if let Err(e) = can_dbc::Dbc::try_from(snippet.as_str()) {
            return Some((pos(&stmt), e.to_string()));
        }
    }
    None
}

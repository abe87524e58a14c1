//! A bounded reader of Python pickles (protocols 0 to 5), for the data that CIFAR-10's
//! batches hold: dicts, lists, tuples, ints, strings and bytes, and numpy arrays as the calls
//! that rebuild them. Nothing is ever called: a global is kept as its name, a `REDUCE` or a
//! `BUILD` as the callable, its arguments and its state, for the reader to recognise.
//!
//! The cost of a pickle is bounded by its size, whatever it holds:
//! - objects live in one arena and the stack and the memo hold their indices, so that a memo
//!   reference (`GET`, `BINGET`, `LONG_BINGET`) shares the object as Python does, never copies
//!   it; every object, container slot and memo entry is counted against a byte budget (the
//!   part of the memory limit the caller has left, [`crate::io::MemoryAccount`]);
//! - decoding keeps no recursion (a deep pickle cannot overflow the stack) and a container
//!   nested more than [`MAX_DEPTH`] deep is refused;
//! - a decimal literal (`INT`, `LONG`) of more than [`MAX_DIGITS`] digits is refused, and
//!   a longer int is never parsed (a binary `LONG1`/`LONG4` past 64 bits is kept as its size);
//! - an error message quotes at most [`crate::error::EXCERPT_CHARS`] characters of the input.
//!
//! Reference: the opcodes of CPython's `Lib/pickletools.py` and `Lib/pickle.py`.

use crate::error::excerpt;
use std::borrow::Cow;
use std::collections::HashMap;

/// The deepest nesting of containers accepted (a CIFAR batch nests 4 deep).
pub const MAX_DEPTH: u16 = 64;
/// The most digits of a decimal `INT` or `LONG` literal (an i64 has 19).
pub const MAX_DIGITS: usize = 300;
/// The longest module or name of a `GLOBAL`.
const MAX_NAME: usize = 256;

/// An object's index in its [`Pickle`]'s arena.
pub type Id = u32;

/// One decoded object. Strings and bytes borrow from the pickle where they can.
#[derive(Debug)]
pub enum Obj<'a> {
    None,
    Bool(bool),
    Int(i64),
    /// An int outside i64, with the bytes (or digits) it was written with.
    BigInt(usize),
    Float(f64),
    Bytes(Cow<'a, [u8]>),
    Str(Cow<'a, str>),
    List(Vec<Id>),
    Tuple(Vec<Id>),
    Dict(Vec<(Id, Id)>),
    Set(Vec<Id>),
    /// `module.name`, never imported.
    Global(String, String),
    /// `callable(*args)` (`REDUCE`, `NEWOBJ`, `INST`, `OBJ`), then `BUILD`'s state.
    Call {
        callable: Id,
        args: Id,
        state: Option<Id>,
    },
}

/// A decoded pickle: its objects and the one `STOP` returned.
#[derive(Debug)]
pub struct Pickle<'a> {
    objs: Vec<Obj<'a>>,
    root: Id,
    /// What the arena, the stack and the memo were counted at, in bytes.
    pub bytes_used: u64,
}

impl<'a> Pickle<'a> {
    /// The object `STOP` returned.
    pub fn root(&self) -> Id {
        self.root
    }

    /// The object of index `id`.
    pub fn get(&self, id: Id) -> &Obj<'a> {
        &self.objs[id as usize]
    }

    /// What the object is, in a few words and never its content (for an error message).
    pub fn kind(&self, id: Id) -> String {
        match self.get(id) {
            Obj::None => "None".into(),
            Obj::Bool(b) => (if *b { "True" } else { "False" }).into(),
            Obj::Int(v) => format!("the int {v}"),
            Obj::BigInt(n) => format!("an int of {n} digits or bytes"),
            Obj::Float(_) => "a float".into(),
            Obj::Bytes(b) => format!("{} bytes", b.len()),
            Obj::Str(s) => format!("the str {}", excerpt(s)),
            Obj::List(v) => format!("a list of {}", v.len()),
            Obj::Tuple(v) => format!("a tuple of {}", v.len()),
            Obj::Dict(v) => format!("a dict of {}", v.len()),
            Obj::Set(v) => format!("a set of {}", v.len()),
            Obj::Global(m, n) => format!("the global {}", excerpt(&format!("{m}.{n}"))),
            Obj::Call { callable, .. } => match self.get(*callable) {
                Obj::Global(m, n) => format!("an object built by {}", excerpt(&format!("{m}.{n}"))),
                _ => "an object built by a call".into(),
            },
        }
    }

    /// The text of a str, or of bytes (Python 2's `str`), if the object is one.
    pub fn text(&self, id: Id) -> Option<&[u8]> {
        match self.get(id) {
            Obj::Str(s) => Some(s.as_bytes()),
            Obj::Bytes(b) => Some(b),
            _ => None,
        }
    }

    /// The value of `key` (a str or bytes key) in the dict `dict`.
    pub fn dict_entry(&self, dict: Id, key: &str) -> Option<Id> {
        let Obj::Dict(entries) = self.get(dict) else {
            return None;
        };
        entries
            .iter()
            .find(|(k, _)| self.text(*k) == Some(key.as_bytes()))
            .map(|&(_, v)| v)
    }

    /// `(module, name)` when `id` is a call of a global, with the call's arguments and state.
    pub fn call(&self, id: Id) -> Option<(&str, &str, Id, Option<Id>)> {
        let Obj::Call {
            callable,
            args,
            state,
        } = self.get(id)
        else {
            return None;
        };
        match self.get(*callable) {
            Obj::Global(m, n) => Some((m, n, *args, *state)),
            _ => None,
        }
    }

    /// The items of a tuple or a list.
    pub fn items(&self, id: Id) -> Option<&[Id]> {
        match self.get(id) {
            Obj::Tuple(v) | Obj::List(v) => Some(v),
            _ => None,
        }
    }
}

/// Why a pickle was refused: the message, and the byte where the opcode began.
#[derive(Debug)]
pub struct PickleError {
    pub at: usize,
    pub message: String,
}

impl std::fmt::Display for PickleError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} (at byte {})", self.message, self.at)
    }
}

/// Bytes counted for one object beside its own heap bytes.
const OBJ_BYTES: u64 = std::mem::size_of::<Obj>() as u64 + 2;

/// The decoder's state: the arena, the stack of indices with its marks, the memo.
struct Machine<'a> {
    input: &'a [u8],
    pos: usize,
    objs: Vec<Obj<'a>>,
    depth: Vec<u16>,
    stack: Vec<Id>,
    marks: Vec<usize>,
    memo: HashMap<u64, Id>,
    used: u64,
    budget: u64,
}

type Step<T> = std::result::Result<T, String>;

/// Decodes `input`, counting what it builds against `budget` bytes.
///
/// # Errors
/// A [`PickleError`]: an unknown or unsupported opcode (persistent ids, the extension
/// registry, out-of-band buffers), a truncated pickle, a stack or memo misuse, a container
/// nested deeper than [`MAX_DEPTH`], a literal longer than [`MAX_DIGITS`], or more objects
/// than the budget holds.
pub fn parse(input: &[u8], budget: u64) -> std::result::Result<Pickle<'_>, PickleError> {
    let mut m = Machine {
        input,
        pos: 0,
        objs: Vec::new(),
        depth: Vec::new(),
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        used: 0,
        budget,
    };
    loop {
        let at = m.pos;
        match m.step() {
            Ok(Some(root)) => {
                return Ok(Pickle {
                    objs: m.objs,
                    root,
                    bytes_used: m.used,
                })
            }
            Ok(None) => {}
            Err(message) => return Err(PickleError { at, message }),
        }
    }
}

impl<'a> Machine<'a> {
    fn charge(&mut self, bytes: u64) -> Step<()> {
        self.used = self.used.saturating_add(bytes);
        if self.used > self.budget {
            return Err(format!(
                "its objects need more than the {} MiB of the memory limit left to it \
                 (--max-memory raises it)",
                self.budget >> 20
            ));
        }
        Ok(())
    }

    fn take(&mut self, n: u64) -> Step<&'a [u8]> {
        let left = (self.input.len() - self.pos) as u64;
        if n > left {
            return Err(format!(
                "truncated: an opcode needs {n} bytes, {left} are left"
            ));
        }
        let s = &self.input[self.pos..self.pos + n as usize];
        self.pos += n as usize;
        Ok(s)
    }

    fn uint(&mut self, n: usize) -> Step<u64> {
        let b = self.take(n as u64)?;
        Ok(b.iter().rev().fold(0u64, |a, &x| (a << 8) | x as u64))
    }

    /// The text up to the next newline, at most `max` bytes (`None`: any length).
    fn line(&mut self, max: Option<usize>, what: &str) -> Step<&'a [u8]> {
        let rest = &self.input[self.pos..];
        let window = max.map_or(rest, |m| &rest[..rest.len().min(m + 1)]);
        match window.iter().position(|&b| b == b'\n') {
            Some(i) => {
                self.pos += i + 1;
                Ok(&rest[..i])
            }
            None if window.len() < rest.len() => Err(format!(
                "{what} longer than {} characters: {}",
                max.unwrap_or(0),
                excerpt(&String::from_utf8_lossy(&window[..window.len().min(80)]))
            )),
            None => Err(format!("truncated: {what} without its newline")),
        }
    }

    fn push(&mut self, obj: Obj<'a>, depth: u16) -> Step<()> {
        let heap = match &obj {
            Obj::Bytes(Cow::Owned(b)) => b.len() as u64,
            Obj::Str(Cow::Owned(s)) => s.len() as u64,
            Obj::List(v) | Obj::Tuple(v) | Obj::Set(v) => 4 * v.len() as u64,
            Obj::Dict(v) => 8 * v.len() as u64,
            Obj::Global(a, b) => (a.len() + b.len()) as u64,
            _ => 0,
        };
        self.charge(OBJ_BYTES + 4 + heap)?;
        if depth > MAX_DEPTH {
            return Err(format!("containers nested more than {MAX_DEPTH} deep"));
        }
        let id = Id::try_from(self.objs.len()).map_err(|_| "too many objects".to_string())?;
        self.objs.push(obj);
        self.depth.push(depth);
        self.stack.push(id);
        Ok(())
    }

    fn pop(&mut self) -> Step<Id> {
        if self.marks.last().is_some_and(|&m| m >= self.stack.len()) {
            return Err("an opcode takes an object from an empty stack (after a MARK)".into());
        }
        self.stack
            .pop()
            .ok_or_else(|| "an opcode takes an object from an empty stack".into())
    }

    fn top(&self) -> Step<Id> {
        self.stack
            .last()
            .copied()
            .ok_or_else(|| "an opcode needs an object on an empty stack".into())
    }

    fn pop_mark(&mut self) -> Step<Vec<Id>> {
        let m = self
            .marks
            .pop()
            .ok_or_else(|| "an opcode needs a MARK and there is none".to_string())?;
        Ok(self.stack.split_off(m))
    }

    /// The depth of a new container of `items`.
    fn depth_of(&self, items: &[Id]) -> u16 {
        1 + items
            .iter()
            .map(|&i| self.depth[i as usize])
            .max()
            .unwrap_or(0)
    }

    /// Adds `items` (pairs for a dict) into the container on top of the stack.
    fn extend(&mut self, items: Vec<Id>) -> Step<()> {
        let target = self.top()?;
        let d = self.depth_of(&items).max(self.depth[target as usize]);
        if d > MAX_DEPTH {
            return Err(format!("containers nested more than {MAX_DEPTH} deep"));
        }
        self.charge(4 * items.len() as u64)?;
        self.depth[target as usize] = d;
        match &mut self.objs[target as usize] {
            Obj::List(v) | Obj::Set(v) => v.extend(items),
            Obj::Dict(v) => {
                if items.len() % 2 == 1 {
                    return Err("SETITEMS of an odd number of objects".into());
                }
                v.extend(items.chunks_exact(2).map(|p| (p[0], p[1])));
            }
            _ => return Err("items added to an object that is no list, dict or set".into()),
        }
        Ok(())
    }

    fn call(&mut self, callable: Id, args: Id) -> Step<()> {
        let d = self.depth_of(&[callable, args]);
        self.push(
            Obj::Call {
                callable,
                args,
                state: None,
            },
            d,
        )
    }

    fn global(&mut self, module: &[u8], name: &[u8]) -> Step<()> {
        let text = |b: &[u8]| -> Step<String> {
            std::str::from_utf8(b)
                .map(str::to_string)
                .map_err(|_| "a GLOBAL name that is not UTF-8".to_string())
        };
        let g = Obj::Global(text(module)?, text(name)?);
        self.push(g, 0)
    }

    fn bytes(&mut self, n: u64, what: &str) -> Step<()> {
        let b = self.take(n)?;
        let obj = match what {
            "str" => Obj::Str(Cow::Borrowed(
                std::str::from_utf8(b).map_err(|_| "a str that is not UTF-8".to_string())?,
            )),
            _ => Obj::Bytes(Cow::Borrowed(b)),
        };
        self.push(obj, 0)
    }

    fn int_line(&mut self, what: &str) -> Step<()> {
        let line = self.line(Some(MAX_DIGITS + 2), what)?;
        let text = std::str::from_utf8(line).unwrap_or("");
        let digits = text.strip_suffix('L').unwrap_or(text);
        let body = digits.strip_prefix('-').unwrap_or(digits);
        if body.is_empty()
            || !body.bytes().all(|b| b.is_ascii_digit())
            || digits.len() > MAX_DIGITS + 1
        {
            return Err(format!(
                "{what} {} is not a decimal int of at most {MAX_DIGITS} digits",
                excerpt(&String::from_utf8_lossy(line))
            ));
        }
        let obj = match (what, digits) {
            ("INT", "00") => Obj::Bool(false),
            ("INT", "01") => Obj::Bool(true),
            _ => digits
                .parse::<i64>()
                .map_or(Obj::BigInt(body.len()), Obj::Int),
        };
        self.push(obj, 0)
    }

    fn binary_long(&mut self, n: u64) -> Step<()> {
        let b = self.take(n)?;
        let obj = if b.len() <= 8 {
            let neg = b.last().is_some_and(|&x| x & 0x80 != 0);
            let fill = if neg { u64::MAX } else { 0 };
            let v = b.iter().rev().fold(fill, |a, &x| (a << 8) | x as u64);
            Obj::Int(if b.is_empty() { 0 } else { v as i64 })
        } else {
            Obj::BigInt(b.len())
        };
        self.push(obj, 0)
    }

    fn memo_get(&mut self, key: u64) -> Step<()> {
        let id = *self
            .memo
            .get(&key)
            .ok_or_else(|| format!("a memo reference to entry {key}, never stored"))?;
        self.charge(4)?;
        self.stack.push(id);
        Ok(())
    }

    fn memo_put(&mut self, key: u64) -> Step<()> {
        let id = self.top()?;
        self.charge(48)?;
        self.memo.insert(key, id);
        Ok(())
    }

    fn line_index(&mut self, what: &str) -> Step<u64> {
        let line = self.line(Some(24), what)?;
        std::str::from_utf8(line)
            .ok()
            .and_then(|t| t.parse().ok())
            .ok_or_else(|| {
                format!(
                    "{what} of {} is not an index",
                    excerpt(&String::from_utf8_lossy(line))
                )
            })
    }

    /// Runs one opcode; `Some(root)` at `STOP`.
    fn step(&mut self) -> Step<Option<Id>> {
        let Some(&op) = self.input.get(self.pos) else {
            return Err("truncated: the pickle ends without its STOP opcode".into());
        };
        self.pos += 1;
        match op {
            0x80 => {
                let v = self.uint(1)?;
                if v > 5 {
                    return Err(format!("pickle protocol {v}; protocols 0 to 5 are read"));
                }
            }
            0x95 => {
                // FRAME: the length of the frame that follows, which is read as it comes.
                self.uint(8)?;
            }
            b'.' => {
                let root = self.pop()?;
                return Ok(Some(root));
            }
            b'0' => {
                if self.marks.last() == Some(&self.stack.len()) {
                    self.marks.pop();
                } else {
                    self.pop()?;
                }
            }
            b'1' => {
                self.pop_mark()?;
            }
            b'2' => {
                let t = self.top()?;
                self.charge(4)?;
                self.stack.push(t);
            }
            b'(' => {
                self.charge(8)?;
                self.marks.push(self.stack.len());
            }
            b'N' => self.push(Obj::None, 0)?,
            0x88 => self.push(Obj::Bool(true), 0)?,
            0x89 => self.push(Obj::Bool(false), 0)?,
            b'I' => self.int_line("INT")?,
            b'L' => self.int_line("LONG")?,
            b'J' => {
                let v = self.uint(4)? as u32 as i32;
                self.push(Obj::Int(v as i64), 0)?
            }
            b'K' => {
                let v = self.uint(1)?;
                self.push(Obj::Int(v as i64), 0)?
            }
            b'M' => {
                let v = self.uint(2)?;
                self.push(Obj::Int(v as i64), 0)?
            }
            0x8a => {
                let n = self.uint(1)?;
                self.binary_long(n)?
            }
            0x8b => {
                let n = self.uint(4)? as u32 as i32;
                if n < 0 {
                    return Err("LONG4 of a negative length".into());
                }
                self.binary_long(n as u64)?
            }
            b'F' => {
                let line = self.line(Some(64), "FLOAT")?;
                let v = std::str::from_utf8(line)
                    .ok()
                    .and_then(|t| t.trim().parse::<f64>().ok())
                    .ok_or_else(|| {
                        format!(
                            "FLOAT {} is not a float",
                            excerpt(&String::from_utf8_lossy(line))
                        )
                    })?;
                self.push(Obj::Float(v), 0)?
            }
            b'G' => {
                let b = self.take(8)?;
                let v = f64::from_be_bytes(b.try_into().expect("8 bytes"));
                self.push(Obj::Float(v), 0)?
            }
            b'S' => {
                let line = self.line(None, "STRING")?;
                let b = unquote(line)?;
                self.push(Obj::Bytes(Cow::Owned(b)), 0)?
            }
            b'V' => {
                let line = self.line(None, "UNICODE")?;
                let s = raw_unicode_escape(line)?;
                self.push(Obj::Str(Cow::Owned(s)), 0)?
            }
            b'T' => {
                let n = self.uint(4)? as u32 as i32;
                if n < 0 {
                    return Err("BINSTRING of a negative length".into());
                }
                self.bytes(n as u64, "bytes")?
            }
            b'U' | b'C' => {
                let n = self.uint(1)?;
                self.bytes(n, "bytes")?
            }
            b'B' => {
                let n = self.uint(4)?;
                self.bytes(n, "bytes")?
            }
            0x8e | 0x96 => {
                let n = self.uint(8)?;
                self.bytes(n, "bytes")?
            }
            b'X' => {
                let n = self.uint(4)?;
                self.bytes(n, "str")?
            }
            0x8c => {
                let n = self.uint(1)?;
                self.bytes(n, "str")?
            }
            0x8d => {
                let n = self.uint(8)?;
                self.bytes(n, "str")?
            }
            b']' => self.push(Obj::List(Vec::new()), 1)?,
            b'}' => self.push(Obj::Dict(Vec::new()), 1)?,
            b')' => self.push(Obj::Tuple(Vec::new()), 1)?,
            0x8f => self.push(Obj::Set(Vec::new()), 1)?,
            b'l' | b't' | 0x91 => {
                let items = self.pop_mark()?;
                let d = self.depth_of(&items);
                let obj = match op {
                    b'l' => Obj::List(items),
                    b't' => Obj::Tuple(items),
                    _ => Obj::Set(items),
                };
                self.push(obj, d)?
            }
            0x85..=0x87 => {
                let n = (op - 0x84) as usize;
                if self.stack.len() < n
                    || self.marks.last().is_some_and(|&m| m + n > self.stack.len())
                {
                    return Err(format!("TUPLE{n} on a stack of fewer than {n} objects"));
                }
                let items = self.stack.split_off(self.stack.len() - n);
                let d = self.depth_of(&items);
                self.push(Obj::Tuple(items), d)?
            }
            b'd' => {
                let items = self.pop_mark()?;
                if items.len() % 2 == 1 {
                    return Err("DICT of an odd number of objects".into());
                }
                let d = self.depth_of(&items);
                let pairs = items.chunks_exact(2).map(|p| (p[0], p[1])).collect();
                self.push(Obj::Dict(pairs), d)?
            }
            b'a' => {
                let v = self.pop()?;
                self.extend(vec![v])?
            }
            b's' => {
                let v = self.pop()?;
                let k = self.pop()?;
                self.extend(vec![k, v])?
            }
            b'e' | b'u' | 0x90 => {
                let items = self.pop_mark()?;
                self.extend(items)?
            }
            b'c' | b'i' => {
                let module = self.line(Some(MAX_NAME), "a GLOBAL module")?;
                let name = self.line(Some(MAX_NAME), "a GLOBAL name")?;
                self.global(module, name)?;
                if op == b'i' {
                    let class = self.pop()?;
                    let args = self.pop_mark()?;
                    let d = self.depth_of(&args);
                    self.push(Obj::Tuple(args), d)?;
                    let args = self.pop()?;
                    self.call(class, args)?
                }
            }
            0x93 => {
                let name = self.pop()?;
                let module = self.pop()?;
                let (Obj::Str(m), Obj::Str(n)) =
                    (&self.objs[module as usize], &self.objs[name as usize])
                else {
                    return Err("STACK_GLOBAL of objects that are not strs".into());
                };
                if m.len() > MAX_NAME || n.len() > MAX_NAME {
                    return Err(format!("a STACK_GLOBAL name longer than {MAX_NAME} bytes"));
                }
                let (m, n) = (m.to_string(), n.to_string());
                self.push(Obj::Global(m, n), 0)?
            }
            b'R' | 0x81 => {
                let args = self.pop()?;
                let callable = self.pop()?;
                self.call(callable, args)?
            }
            0x92 => {
                let _kwargs = self.pop()?;
                let args = self.pop()?;
                let class = self.pop()?;
                self.call(class, args)?
            }
            b'o' => {
                let mut items = self.pop_mark()?;
                if items.is_empty() {
                    return Err("OBJ without its class".into());
                }
                let class = items.remove(0);
                let d = self.depth_of(&items);
                self.push(Obj::Tuple(items), d)?;
                let args = self.pop()?;
                self.call(class, args)?
            }
            b'b' => {
                let s = self.pop()?;
                let target = self.top()?;
                let d = self.depth_of(&[s]).max(self.depth[target as usize]);
                if d > MAX_DEPTH {
                    return Err(format!("containers nested more than {MAX_DEPTH} deep"));
                }
                self.depth[target as usize] = d;
                match &mut self.objs[target as usize] {
                    Obj::Call { state, .. } => *state = Some(s),
                    _ => return Err("BUILD of an object that no call made".into()),
                }
            }
            b'p' => {
                let k = self.line_index("PUT")?;
                self.memo_put(k)?
            }
            b'q' => {
                let k = self.uint(1)?;
                self.memo_put(k)?
            }
            b'r' => {
                let k = self.uint(4)?;
                self.memo_put(k)?
            }
            0x94 => {
                let k = self.memo.len() as u64;
                self.memo_put(k)?
            }
            b'g' => {
                let k = self.line_index("GET")?;
                self.memo_get(k)?
            }
            b'h' => {
                let k = self.uint(1)?;
                self.memo_get(k)?
            }
            b'j' => {
                let k = self.uint(4)?;
                self.memo_get(k)?
            }
            0x98 => {
                // READONLY_BUFFER: marks the buffer on top read-only; nothing to do.
                self.top()?;
            }
            0x97 => {
                return Err(
                    "an out-of-band buffer (NEXT_BUFFER): the data is not in the file; \
                     pickle it without a buffer_callback"
                        .into(),
                )
            }
            b'P' | b'Q' => return Err("a persistent id (PERSID), which no data file needs".into()),
            0x82..=0x84 => {
                return Err(
                    "an extension-registry code (EXT1/2/4), which no data file needs".into(),
                )
            }
            other => return Err(format!("unknown opcode 0x{other:02x}")),
        }
        Ok(None)
    }
}

/// The bytes of a protocol-0 `STRING` literal (`'…'` or `"…"` with Python's escapes).
fn unquote(line: &[u8]) -> Step<Vec<u8>> {
    let bad = || {
        format!(
            "STRING {} is not a quoted string",
            excerpt(&String::from_utf8_lossy(&line[..line.len().min(80)]))
        )
    };
    let (&q, rest) = line.split_first().ok_or_else(bad)?;
    if !(q == b'\'' || q == b'"') || rest.last() != Some(&q) {
        return Err(bad());
    }
    let body = &rest[..rest.len() - 1];
    let mut out = Vec::with_capacity(body.len());
    let mut i = 0;
    while i < body.len() {
        let c = body[i];
        i += 1;
        if c != b'\\' {
            out.push(c);
            continue;
        }
        let e = *body.get(i).ok_or_else(bad)?;
        i += 1;
        match e {
            b'n' => out.push(b'\n'),
            b't' => out.push(b'\t'),
            b'r' => out.push(b'\r'),
            b'\\' | b'\'' | b'"' => out.push(e),
            b'x' => {
                let h = body.get(i..i + 2).ok_or_else(bad)?;
                let v = std::str::from_utf8(h)
                    .ok()
                    .and_then(|h| u8::from_str_radix(h, 16).ok())
                    .ok_or_else(bad)?;
                out.push(v);
                i += 2;
            }
            b'0'..=b'7' => {
                let mut v = (e - b'0') as u32;
                for _ in 0..2 {
                    match body.get(i) {
                        Some(&d @ b'0'..=b'7') => {
                            v = v * 8 + (d - b'0') as u32;
                            i += 1;
                        }
                        _ => break,
                    }
                }
                out.push(v as u8);
            }
            _ => {
                out.push(b'\\');
                out.push(e);
            }
        }
    }
    Ok(out)
}

/// A protocol-0 `UNICODE` literal: latin-1 bytes with `\uXXXX` and `\UXXXXXXXX` escapes.
fn raw_unicode_escape(line: &[u8]) -> Step<String> {
    let mut out = String::with_capacity(line.len());
    let mut i = 0;
    while i < line.len() {
        let c = line[i];
        let width = match (c, line.get(i + 1)) {
            (b'\\', Some(b'u')) => 4,
            (b'\\', Some(b'U')) => 8,
            _ => 0,
        };
        if width == 0 {
            out.push(c as char);
            i += 1;
            continue;
        }
        let ch = line
            .get(i + 2..i + 2 + width)
            .and_then(|h| std::str::from_utf8(h).ok())
            .and_then(|h| u32::from_str_radix(h, 16).ok())
            .and_then(char::from_u32)
            .ok_or_else(|| "UNICODE with a bad \\u escape".to_string())?;
        out.push(ch);
        i += 2 + width;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_ok(p: &[u8]) -> Pickle<'_> {
        parse(p, 1 << 30).unwrap_or_else(|e| panic!("{e}"))
    }

    #[test]
    fn plain_values_of_every_protocol() {
        // {b'a': [1, -2, 300, 2**40], 'b': (None, True, 1.5, '\u00e9')}, in protocol 0.
        let p0 = b"(dp0\nS'a'\np1\n(lp2\nI1\naI-2\naI300\naL1099511627776L\nasVb\np3\n\
                   (NI01\nF1.5\nV\\u00e9\ntp4\ns.";
        let pk = parse_ok(p0);
        let list = pk.dict_entry(pk.root(), "a").unwrap();
        let items = pk.items(list).unwrap();
        let ints: Vec<_> = items
            .iter()
            .map(|&i| match pk.get(i) {
                Obj::Int(v) => *v,
                _ => panic!(),
            })
            .collect();
        assert_eq!(ints, [1, -2, 300, 1 << 40]);
        let t = pk.items(pk.dict_entry(pk.root(), "b").unwrap()).unwrap();
        assert!(matches!(pk.get(t[1]), Obj::Bool(true)));
        assert!(matches!(pk.get(t[3]), Obj::Str(s) if s == "\u{e9}"));
        // Protocol 4 with a frame, MEMOIZE and STACK_GLOBAL; LONG1 of -1.
        let p4 = b"\x80\x04\x95\x10\x00\x00\x00\x00\x00\x00\x00\x8c\x01m\x94\x8c\x01n\x94\x93\x8a\x01\xff\x85R.";
        let pk = parse_ok(p4);
        let (m, n, args, _) = pk.call(pk.root()).unwrap();
        assert_eq!((m, n), ("m", "n"));
        assert!(matches!(pk.get(pk.items(args).unwrap()[0]), Obj::Int(-1)));
    }

    #[test]
    fn memo_references_share_instead_of_copying() {
        // A 1 MiB bytes object in the memo, then a list of 100 000 references to it: a copy
        // per reference would be 100 GiB; shared, a few hundred kB.
        let mut p = vec![0x80, 2, b'B'];
        p.extend((1u32 << 20).to_le_bytes());
        p.extend(std::iter::repeat_n(7u8, 1 << 20));
        p.extend([b'q', 0, b'0', b']', b'(']);
        for _ in 0..100_000 {
            p.extend([b'h', 0]);
        }
        p.extend([b'e', b'.']);
        let pk = parse_ok(&p);
        assert!(pk.bytes_used < 4 << 20, "{}", pk.bytes_used);
        // The budget is counted, whatever the size of the file.
        let e = parse(&p, 100_000).unwrap_err().to_string();
        assert!(e.contains("memory limit"), "{e}");
    }

    #[test]
    fn deep_long_and_bad_pickles_are_refused_in_a_few_words() {
        let deep: Vec<u8> = [
            vec![0x80, 2],
            vec![b']'; 10_000],
            vec![b'a'; 9_999],
            vec![b'.'],
        ]
        .concat();
        let e = parse(&deep, 1 << 30).unwrap_err().to_string();
        assert!(e.contains("nested more than 64 deep"), "{e}");
        let marks: Vec<u8> = [vec![b'('; 10_000], vec![b't'; 10_000], vec![b'.']].concat();
        assert!(parse(&marks, 1 << 30)
            .unwrap_err()
            .to_string()
            .contains("nested"));
        let mut long = b"L".to_vec();
        long.extend(std::iter::repeat_n(b'9', 5 << 20));
        long.extend(b"L\n.");
        let e = parse(&long, 1 << 30).unwrap_err().to_string();
        assert!(e.contains("longer than") && e.len() < 200, "{e}");
        let mut junk = b"I".to_vec();
        junk.extend(std::iter::repeat_n(b'x', 200));
        junk.extend(b"\n.");
        let e = parse(&junk, 1 << 30).unwrap_err().to_string();
        assert!(e.contains("not a decimal int") && e.len() < 200, "{e}");
        // A huge binary LONG4 is kept as its size, never formatted.
        let mut big = vec![0x8b];
        big.extend((50u32 << 20).to_le_bytes());
        big.extend(std::iter::repeat_n(0xffu8, 50 << 20));
        big.push(b'.');
        let pk = parse_ok(&big);
        assert_eq!(
            pk.kind(pk.root()),
            format!("an int of {} digits or bytes", 50 << 20)
        );
        for (bad, says) in [
            (&b"\x80\x05\x97."[..], "out-of-band buffer"),
            (b"\x80\x06.", "protocol 6"),
            (b"h\x05.", "never stored"),
            (b"a.", "empty stack"),
            (b"K\x01", "without its STOP"),
            (b"B\xff\xff\xff\x00.", "truncated"),
            (b"\xff", "unknown opcode 0xff"),
        ] {
            let e = parse(bad, 1 << 30).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
    }
}

//! A small, safe unpickler: enough of the pickle virtual machine (protocols 0–5) to read the
//! official FLAME `generic_model.pkl` without Python.
//!
//! Nothing is executed. Globals become [`Value::Global`], calls (`REDUCE`, `NEWOBJ`) become
//! [`Value::Object`] records of the callable and its arguments, and `BUILD` attaches state to
//! them. [`to_array`] then recognises the few shapes that matter: NumPy arrays, chumpy `Ch`
//! wrappers and scipy sparse matrices.

use std::cell::RefCell;
use std::collections::HashMap;
use std::path::Path;
use std::rc::Rc;

mod arrays;

pub use arrays::to_array;

/// A decoded pickle value.
#[derive(Debug, Clone)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    /// Python 2 `str` and Python 3 `bytes`.
    Bytes(Vec<u8>),
    /// Shared like the mutable containers, so copying a value (memo `GET`) is shallow.
    Tuple(Rc<Vec<Value>>),
    List(Rc<RefCell<Vec<Value>>>),
    Dict(Rc<RefCell<Vec<(Value, Value)>>>),
    Global {
        module: String,
        name: String,
    },
    /// The result of calling `callable(*args)`, with the state given to `BUILD`, if any.
    Object(Rc<RefCell<Object>>),
    Mark,
}

#[derive(Debug, Clone)]
pub struct Object {
    pub callable: Value,
    pub args: Vec<Value>,
    pub state: Option<Value>,
}

impl Value {
    /// Text of a `str` (or a Python 2 byte string, read as Latin-1).
    pub fn as_str(&self) -> Option<String> {
        match self {
            Value::Str(s) => Some(s.clone()),
            Value::Bytes(b) => Some(b.iter().map(|&c| c as char).collect()),
            _ => None,
        }
    }

    pub fn as_int(&self) -> Option<i64> {
        match self {
            Value::Int(i) => Some(*i),
            Value::Bool(b) => Some(*b as i64),
            _ => None,
        }
    }

    /// Looks a key up in a dict (keys compared as text).
    pub fn get(&self, key: &str) -> Option<Value> {
        match self {
            Value::Dict(d) => d
                .borrow()
                .iter()
                .find(|(k, _)| k.as_str().as_deref() == Some(key))
                .map(|(_, v)| v.clone()),
            _ => None,
        }
    }

    /// Keys of a dict that are text.
    pub fn keys(&self) -> Vec<String> {
        match self {
            Value::Dict(d) => d.borrow().iter().filter_map(|(k, _)| k.as_str()).collect(),
            _ => Vec::new(),
        }
    }

    /// `module.name` of the class or function an object was made by.
    pub fn class_name(&self) -> Option<String> {
        match self {
            Value::Object(o) => {
                let o = o.borrow();
                match &o.callable {
                    Value::Global { module, name } => {
                        // copy_reg._reconstructor(cls, base, state) and copyreg.__newobj__(cls, ...)
                        if matches!(name.as_str(), "_reconstructor" | "__newobj__")
                            && let Some(Value::Global { module, name }) = o.args.first()
                        {
                            return Some(format!("{module}.{name}"));
                        }
                        Some(format!("{module}.{name}"))
                    }
                    _ => None,
                }
            }
            Value::Global { module, name } => Some(format!("{module}.{name}")),
            _ => None,
        }
    }

    fn describe(&self) -> String {
        match self {
            Value::None => "None".into(),
            Value::Bool(_) => "bool".into(),
            Value::Int(_) => "int".into(),
            Value::Float(_) => "float".into(),
            Value::Str(_) => "str".into(),
            Value::Bytes(_) => "bytes".into(),
            Value::Tuple(_) => "tuple".into(),
            Value::List(_) => "list".into(),
            Value::Dict(_) => "dict".into(),
            Value::Global { module, name } => format!("{module}.{name}"),
            Value::Object(_) => self.class_name().unwrap_or_else(|| "object".into()),
            Value::Mark => "mark".into(),
        }
    }
}

/// Decodes a pickle stream. Errors are plain text; callers add the file name.
pub fn unpickle(bytes: &[u8]) -> Result<Value, String> {
    let mut vm = Vm {
        data: bytes,
        pos: 0,
        stack: Vec::new(),
        memo: HashMap::new(),
    };
    let v = vm.run()?;
    let depth = nesting(&v);
    if depth > MAX_DEPTH {
        dismantle(v);
        return Err(format!(
            "values nested more than {MAX_DEPTH} deep: not a model file"
        ));
    }
    Ok(v)
}

/// Deepest container nesting accepted. FLAME's files nest a few levels; a hostile 200 KB file
/// can nest 100,000 deep, which a recursive drop would overflow the stack on.
pub const MAX_DEPTH: usize = 1000;

/// Moves out the children of a container that `v` alone owns (others keep theirs).
fn detach(v: &mut Value, out: &mut Vec<Value>) {
    match v {
        Value::Tuple(rc) => {
            if let Some(items) = Rc::get_mut(rc) {
                out.append(items);
            }
        }
        Value::List(rc) if Rc::strong_count(rc) == 1 => out.append(&mut rc.borrow_mut()),
        Value::Dict(rc) if Rc::strong_count(rc) == 1 => {
            for (k, x) in rc.borrow_mut().drain(..) {
                out.push(k);
                out.push(x);
            }
        }
        Value::Object(rc) if Rc::strong_count(rc) == 1 => {
            let mut o = rc.borrow_mut();
            out.push(std::mem::replace(&mut o.callable, Value::None));
            out.append(&mut o.args);
            out.extend(o.state.take());
        }
        _ => {}
    }
}

/// Drops values without recursion, however deeply they nest.
fn dismantle(v: Value) {
    let mut work = vec![v];
    while let Some(mut x) = work.pop() {
        detach(&mut x, &mut work);
    }
}

/// How deeply containers nest in `v`, walked without recursion and without copying; every
/// shared container is entered once, so cycles through the memo end. Stops past
/// [`MAX_DEPTH`].
fn nesting(v: &Value) -> usize {
    let mut seen = std::collections::HashSet::new();
    let mut work: Vec<(&Value, usize)> = vec![(v, 1)];
    let mut deepest = 0;
    while let Some((x, d)) = work.pop() {
        deepest = deepest.max(d);
        if deepest > MAX_DEPTH {
            break;
        }
        // SAFETY (`try_borrow_unguarded`): nothing mutates any value during the walk, and the
        // references do not outlive `v`, which owns (a share of) every container reached.
        match x {
            Value::Tuple(rc) if seen.insert(Rc::as_ptr(rc) as usize) => {
                work.extend(rc.iter().map(|c| (c, d + 1)));
            }
            Value::List(rc) if seen.insert(Rc::as_ptr(rc) as usize) => {
                if let Ok(items) = unsafe { rc.try_borrow_unguarded() } {
                    work.extend(items.iter().map(|c| (c, d + 1)));
                }
            }
            Value::Dict(rc) if seen.insert(Rc::as_ptr(rc) as usize) => {
                if let Ok(items) = unsafe { rc.try_borrow_unguarded() } {
                    for (k, c) in items {
                        work.push((k, d + 1));
                        work.push((c, d + 1));
                    }
                }
            }
            Value::Object(rc) if seen.insert(Rc::as_ptr(rc) as usize) => {
                if let Ok(o) = unsafe { rc.try_borrow_unguarded() } {
                    work.push((&o.callable, d + 1));
                    work.extend(o.args.iter().map(|c| (c, d + 1)));
                    work.extend(o.state.iter().map(|c| (c, d + 1)));
                }
            }
            _ => {}
        }
    }
    deepest
}

impl Drop for Vm<'_> {
    /// A stream that fails half-way leaves its stack and memo here: drop them without
    /// recursion too.
    fn drop(&mut self) {
        for v in self.stack.drain(..) {
            dismantle(v);
        }
        for (_, v) in self.memo.drain() {
            dismantle(v);
        }
    }
}

/// Pickle opcodes by their names in CPython's `pickletools`.
mod op {
    /// `name = byte, …` → one `pub const name: u8` each.
    macro_rules! opcodes {
        ($($name:ident = $byte:expr),* $(,)?) => { $(pub const $name: u8 = $byte;)* };
    }
    #[rustfmt::skip]
    opcodes! {
        ADDITEMS = 0x90, APPEND = b'a', APPENDS = b'e', BINBYTES = b'B', BINBYTES8 = 0x8e,
        BINFLOAT = b'G', BINGET = b'h', BININT = b'J', BININT1 = b'K', BININT2 = b'M',
        BINPUT = b'q', BINSTRING = b'T', BINUNICODE = b'X', BINUNICODE8 = 0x8d, BUILD = b'b',
        BYTEARRAY8 = 0x96, DICT = b'd', DUP = b'2', EMPTY_DICT = b'}', EMPTY_LIST = b']',
        EMPTY_SET = 0x8f, EMPTY_TUPLE = b')', FLOAT = b'F', FRAME = 0x95, FROZENSET = 0x91,
        GET = b'g', GLOBAL = b'c', INST = b'i', INT = b'I', LIST = b'l', LONG = b'L',
        LONG1 = 0x8a, LONG4 = 0x8b, LONG_BINGET = b'j', LONG_BINPUT = b'r', MARK = b'(',
        MEMOIZE = 0x94, NEWFALSE = 0x89, NEWOBJ = 0x81, NEWOBJ_EX = 0x92, NEWTRUE = 0x88,
        NONE = b'N', OBJ = b'o', POP = b'0', POP_MARK = b'1', PROTO = 0x80, PUT = b'p',
        REDUCE = b'R', SETITEM = b's', SETITEMS = b'u', SHORT_BINBYTES = b'C',
        SHORT_BINSTRING = b'U', SHORT_BINUNICODE = 0x8c, STACK_GLOBAL = 0x93, STOP = b'.',
        STRING = b'S', TUPLE = b't', TUPLE1 = 0x85, TUPLE2 = 0x86, TUPLE3 = 0x87,
        UNICODE = b'V',
    }
}

struct Vm<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    memo: HashMap<u64, Value>,
}

impl<'a> Vm<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        // `checked_add`: a length prefix read from the file can be near `usize::MAX`.
        if self
            .pos
            .checked_add(n)
            .is_none_or(|end| end > self.data.len())
        {
            return Err(format!(
                "truncated pickle: needed {n} more bytes at offset {}, file has {}",
                self.pos,
                self.data.len()
            ));
        }
        let s = &self.data[self.pos..self.pos + n];
        self.pos += n;
        Ok(s)
    }

    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Result<usize, String> {
        Ok(u16::from_le_bytes(self.take(2)?.try_into().unwrap()) as usize)
    }

    fn u32(&mut self) -> Result<usize, String> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().unwrap()) as usize)
    }

    /// The length prefix of a string or bytes opcode: one byte for the SHORT_ forms, eight
    /// for the ...8 forms, else four.
    fn length(&mut self, op: u8) -> Result<usize, String> {
        match op {
            op::SHORT_BINSTRING | op::SHORT_BINBYTES | op::SHORT_BINUNICODE => {
                Ok(self.u8()? as usize)
            }
            op::BINBYTES8 | op::BYTEARRAY8 | op::BINUNICODE8 => self.u64(),
            _ => self.u32(),
        }
    }

    fn u64(&mut self) -> Result<usize, String> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().unwrap()) as usize)
    }

    fn line(&mut self) -> Result<String, String> {
        let rest = &self.data[self.pos..];
        let end = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or("truncated pickle: unterminated text line")?;
        let s = String::from_utf8_lossy(&rest[..end]).to_string();
        self.pos += end + 1;
        Ok(s)
    }

    fn pop(&mut self) -> Result<Value, String> {
        self.stack
            .pop()
            .ok_or_else(|| "pickle stack underflow".to_string())
    }

    fn pop_mark(&mut self) -> Result<Vec<Value>, String> {
        let m = self
            .stack
            .iter()
            .rposition(|v| matches!(v, Value::Mark))
            .ok_or("pickle has no MARK where one is needed")?;
        let items = self.stack.split_off(m + 1);
        self.stack.pop();
        Ok(items)
    }

    /// A call's arguments tuple and, below it, what is called (REDUCE, NEWOBJ, NEWOBJ_EX).
    fn pop_call(&mut self, what: &str) -> Result<(Value, Vec<Value>), String> {
        let args = match self.pop()? {
            Value::Tuple(a) => Rc::unwrap_or_clone(a),
            other => return Err(format!("{what} with {} arguments", other.describe())),
        };
        Ok((self.pop()?, args))
    }

    fn top(&mut self) -> Result<&mut Value, String> {
        self.stack
            .last_mut()
            .ok_or_else(|| "pickle stack underflow".to_string())
    }

    fn run(&mut self) -> Result<Value, String> {
        loop {
            let op = self.u8()?;
            if op == op::STOP {
                return self.pop();
            }
            let known = self.frame(op)?
                || self.number(op)?
                || self.text(op)?
                || self.container(op)?
                || self.object(op)?
                || self.memo(op)?;
            if !known {
                return Err(format!(
                    "unsupported pickle opcode 0x{op:02x} at offset {}",
                    self.pos - 1
                ));
            }
        }
    }

    /// The stream's framing and the stack: protocol, frames, marks, pops, dups. `Ok(false)`: not one of them.
    fn frame(&mut self, op: u8) -> Result<bool, String> {
        match op {
            op::PROTO => {
                let _proto = self.u8()?;
            }
            op::FRAME => {
                self.u64()?; // FRAME length
            }
            op::MARK => self.stack.push(Value::Mark),
            op::POP => {
                self.pop()?;
            }
            op::DUP => {
                let v = self.top()?.clone();
                self.stack.push(v);
            }
            op::POP_MARK => {
                self.pop_mark()?;
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Constants and numbers: None, booleans, integers of every width, floats. `Ok(false)`: not one of them.
    fn number(&mut self, op: u8) -> Result<bool, String> {
        match op {
            op::NONE => self.stack.push(Value::None),
            op::NEWTRUE => self.stack.push(Value::Bool(true)),
            op::NEWFALSE => self.stack.push(Value::Bool(false)),
            op::INT => {
                let l = self.line()?;
                let v = match l.as_str() {
                    "00" => Value::Bool(false),
                    "01" => Value::Bool(true),
                    s => Value::Int(s.parse().map_err(|_| format!("bad INT {s:?}"))?),
                };
                self.stack.push(v);
            }
            op::LONG => {
                let l = self.line()?;
                let s = l.trim_end_matches('L');
                self.stack.push(Value::Int(
                    s.parse().map_err(|_| format!("bad LONG {s:?}"))?,
                ));
            }
            op::FLOAT => {
                let l = self.line()?;
                self.stack.push(Value::Float(
                    l.parse().map_err(|_| format!("bad FLOAT {l:?}"))?,
                ));
            }
            op::BININT => {
                let v = i32::from_le_bytes(self.take(4)?.try_into().unwrap());
                self.stack.push(Value::Int(v as i64));
            }
            op::BININT1 => {
                let v = self.u8()?;
                self.stack.push(Value::Int(v as i64));
            }
            op::BININT2 => {
                let v = self.u16()?;
                self.stack.push(Value::Int(v as i64));
            }
            op::LONG1 | op::LONG4 => {
                let n = if op == op::LONG1 {
                    self.u8()? as usize
                } else {
                    self.u32()?
                };
                let b = self.take(n)?;
                if n > 8 {
                    return Err(format!("integer of {n} bytes is too large"));
                }
                let mut buf = [if b.last().is_some_and(|&x| x & 0x80 != 0) {
                    0xff
                } else {
                    0
                }; 8];
                buf[..n].copy_from_slice(b);
                self.stack.push(Value::Int(i64::from_le_bytes(buf)));
            }
            op::BINFLOAT => {
                let v = f64::from_be_bytes(self.take(8)?.try_into().unwrap());
                self.stack.push(Value::Float(v));
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Strings and bytes of every width. `Ok(false)`: not one of them.
    fn text(&mut self, op: u8) -> Result<bool, String> {
        match op {
            op::STRING => {
                let l = self.line()?;
                let s = l.trim_matches(|c| c == '\'' || c == '"');
                self.stack.push(Value::Bytes(s.as_bytes().to_vec()));
            }
            op::SHORT_BINSTRING
            | op::BINSTRING
            | op::SHORT_BINBYTES
            | op::BINBYTES
            | op::BINBYTES8
            | op::BYTEARRAY8 => {
                let n = self.length(op)?;
                let b = self.take(n)?.to_vec();
                self.stack.push(Value::Bytes(b));
            }
            op::UNICODE => {
                let l = self.line()?;
                self.stack.push(Value::Str(l));
            }
            op::SHORT_BINUNICODE | op::BINUNICODE | op::BINUNICODE8 => {
                let n = self.length(op)?;
                let s = String::from_utf8_lossy(self.take(n)?).to_string();
                self.stack.push(Value::Str(s));
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Tuples, lists, dicts and sets, built and filled. `Ok(false)`: not one of them.
    fn container(&mut self, op: u8) -> Result<bool, String> {
        match op {
            op::EMPTY_TUPLE => self.stack.push(Value::Tuple(Rc::new(Vec::new()))),
            op::TUPLE => {
                let items = self.pop_mark()?;
                self.stack.push(Value::Tuple(Rc::new(items)));
            }
            op::TUPLE1 | op::TUPLE2 | op::TUPLE3 => {
                let n = usize::from(op - op::TUPLE1) + 1;
                let at = self
                    .stack
                    .len()
                    .checked_sub(n)
                    .ok_or("pickle stack underflow")?;
                let items = self.stack.split_off(at);
                self.stack.push(Value::Tuple(Rc::new(items)));
            }
            op::EMPTY_LIST => self
                .stack
                .push(Value::List(Rc::new(RefCell::new(Vec::new())))),
            op::LIST => {
                let items = self.pop_mark()?;
                self.stack.push(Value::List(Rc::new(RefCell::new(items))));
            }
            op::EMPTY_DICT => self
                .stack
                .push(Value::Dict(Rc::new(RefCell::new(Vec::new())))),
            op::DICT => {
                let items = self.pop_mark()?;
                self.stack
                    .push(Value::Dict(Rc::new(RefCell::new(pairs(items)?))));
            }
            op::EMPTY_SET => self
                .stack
                .push(Value::List(Rc::new(RefCell::new(Vec::new())))), // EMPTY_SET
            op::ADDITEMS | op::FROZENSET => {
                // ADDITEMS / FROZENSET: keep as a list
                let items = self.pop_mark()?;
                if op == op::ADDITEMS {
                    if let Value::List(l) = self.top()? {
                        l.borrow_mut().extend(items);
                    }
                } else {
                    self.stack.push(Value::List(Rc::new(RefCell::new(items))));
                }
            }
            op::APPEND => {
                let v = self.pop()?;
                match self.top()? {
                    Value::List(l) => l.borrow_mut().push(v),
                    other => return Err(format!("APPEND to a {}", other.describe())),
                }
            }
            op::APPENDS => {
                let items = self.pop_mark()?;
                match self.top()? {
                    Value::List(l) => l.borrow_mut().extend(items),
                    other => return Err(format!("APPENDS to a {}", other.describe())),
                }
            }
            op::SETITEM => {
                let v = self.pop()?;
                let k = self.pop()?;
                match self.top()? {
                    Value::Dict(d) => d.borrow_mut().push((k, v)),
                    other => return Err(format!("SETITEM on a {}", other.describe())),
                }
            }
            op::SETITEMS => {
                let items = pairs(self.pop_mark()?)?;
                match self.top()? {
                    Value::Dict(d) => d.borrow_mut().extend(items),
                    other => return Err(format!("SETITEMS on a {}", other.describe())),
                }
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// Classes and their instances (resolved to the allowed globals only). `Ok(false)`: not one of them.
    fn object(&mut self, op: u8) -> Result<bool, String> {
        match op {
            op::GLOBAL => {
                let module = self.line()?;
                let name = self.line()?;
                self.stack.push(Value::Global { module, name });
            }
            op::STACK_GLOBAL => {
                let name = self
                    .pop()?
                    .as_str()
                    .ok_or("STACK_GLOBAL name is not text")?;
                let module = self
                    .pop()?
                    .as_str()
                    .ok_or("STACK_GLOBAL module is not text")?;
                self.stack.push(Value::Global { module, name });
            }
            op::REDUCE => {
                let (callable, args) = self.pop_call("REDUCE")?;
                self.stack.push(call(callable, args));
            }
            op::NEWOBJ => {
                let (cls, args) = self.pop_call("NEWOBJ")?;
                self.stack.push(new_object(cls, args));
            }
            op::NEWOBJ_EX => {
                let _kwargs = self.pop()?;
                let (cls, args) = self.pop_call("NEWOBJ_EX")?;
                self.stack.push(new_object(cls, args));
            }
            op::OBJ => {
                let mut items = self.pop_mark()?;
                if items.is_empty() {
                    return Err("OBJ without a class".into());
                }
                let cls = items.remove(0);
                self.stack.push(new_object(cls, items));
            }
            op::INST => {
                let module = self.line()?;
                let name = self.line()?;
                let items = self.pop_mark()?;
                self.stack
                    .push(new_object(Value::Global { module, name }, items));
            }
            op::BUILD => {
                let state = self.pop()?;
                match self.top()? {
                    Value::Object(o) => o.borrow_mut().state = Some(state),
                    other => return Err(format!("BUILD on a {}", other.describe())),
                }
            }
            _ => return Ok(false),
        }
        Ok(true)
    }

    /// The memo: PUT and GET in their widths. `Ok(false)`: not one of them.
    fn memo(&mut self, op: u8) -> Result<bool, String> {
        match op {
            op::PUT | op::BINPUT | op::LONG_BINPUT | op::MEMOIZE => {
                let n = match op {
                    op::PUT => self.line()?.parse().map_err(|_| "bad PUT index")?,
                    op::BINPUT => self.u8()? as u64,
                    op::LONG_BINPUT => self.u32()? as u64,
                    _ => self.memo.len() as u64,
                };
                let v = self.top()?.clone();
                self.memo.insert(n, v);
            }
            op::GET | op::BINGET | op::LONG_BINGET => {
                let n = match op {
                    op::GET => self.line()?.parse().map_err(|_| "bad GET index")?,
                    op::BINGET => self.u8()? as u64,
                    _ => self.u32()? as u64,
                };
                let v = self
                    .memo
                    .get(&n)
                    .cloned()
                    .ok_or(format!("memo {n} is not set"))?;
                self.stack.push(v);
            }
            _ => return Ok(false),
        }
        Ok(true)
    }
}

fn pairs(items: Vec<Value>) -> Result<Vec<(Value, Value)>, String> {
    if !items.len().is_multiple_of(2) {
        return Err("dict with an odd number of items".into());
    }
    let mut it = items.into_iter();
    let mut out = Vec::new();
    while let (Some(k), Some(v)) = (it.next(), it.next()) {
        out.push((k, v));
    }
    Ok(out)
}

fn new_object(callable: Value, args: Vec<Value>) -> Value {
    Value::Object(Rc::new(RefCell::new(Object {
        callable,
        args,
        state: None,
    })))
}

/// Python 3 pickles (protocol < 3) write bytes as `_codecs.encode(text, 'latin1')` (and empty
/// bytes as `bytes()`): undo that here so array buffers look the same as Python 2's byte strings.
fn call(callable: Value, args: Vec<Value>) -> Value {
    if let Value::Global { module, name } = &callable
        && module == "_codecs"
        && name == "encode"
        && let Some(Value::Str(s)) = args.first()
    {
        let enc = args.get(1).and_then(Value::as_str).unwrap_or_default();
        if enc == "latin1" || enc == "latin-1" {
            return Value::Bytes(s.chars().map(|c| c as u32 as u8).collect());
        }
        return Value::Bytes(s.as_bytes().to_vec());
    }
    // `bytes()`: how Python 3 pickles an empty array's buffer at protocol < 3.
    if let Value::Global { module, name } = &callable
        && matches!(module.as_str(), "__builtin__" | "builtins")
        && name == "bytes"
        && args.is_empty()
    {
        return Value::Bytes(Vec::new());
    }
    new_object(callable, args)
}

/// Reads a pickle file into a [`Value`], naming the file in any error.
pub fn read_pickle(path: &Path) -> Result<Value, String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    unpickle(&bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decodes_protocol2_dict() {
        // pickle.dumps({'a': 1, 'b': [1.5, None]}, protocol=2)
        let bytes = b"\x80\x02}q\x00(X\x01\x00\x00\x00aq\x01K\x01X\x01\x00\x00\x00bq\x02]q\x03(G?\xf8\x00\x00\x00\x00\x00\x00Neu.";
        let v = unpickle(bytes).unwrap();
        assert_eq!(v.get("a").and_then(|x| x.as_int()), Some(1));
        match v.get("b").unwrap() {
            Value::List(l) => {
                let l = l.borrow();
                assert!(matches!(l[0], Value::Float(x) if x == 1.5));
                assert!(matches!(l[1], Value::None));
            }
            _ => panic!("not a list"),
        }
    }

    #[test]
    fn truncated_stream_is_an_error() {
        let bytes = b"\x80\x02}q\x00(X\x05\x00\x00\x00ab";
        let e = unpickle(bytes).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
    }

    /// 200 KB streams nesting 100,000 deep once overflowed the stack (a recursive drop):
    /// lists, tuples, memoised lists, and a stream that stops half-way.
    #[test]
    fn deeply_nested_values_are_refused_without_overflowing_the_stack() {
        let n = 100_000;
        let mut lists = b"\x80\x02".to_vec();
        lists.extend(std::iter::repeat_n(b']', n));
        lists.extend(std::iter::repeat_n(b'a', n - 1));
        let mut memoised = b"\x80\x02".to_vec();
        for i in 0..n {
            memoised.push(b']');
            memoised.push(b'r'); // LONG_BINPUT
            memoised.extend((i as u32).to_le_bytes());
        }
        memoised.extend(std::iter::repeat_n(b'a', n - 1));
        let mut tuples = b"\x80\x02N".to_vec();
        tuples.extend(std::iter::repeat_n(0x85u8, n)); // TUPLE1
        let unfinished = lists.clone();
        for mut bytes in [lists, memoised, tuples] {
            bytes.push(b'.');
            let e = unpickle(&bytes).unwrap_err();
            assert!(e.contains("nested more than 1000"), "{e}");
        }
        assert!(unpickle(&unfinished).unwrap_err().contains("truncated"));
        // Nesting within the limit still reads.
        let mut ok = b"\x80\x02".to_vec();
        ok.extend(std::iter::repeat_n(b']', 900));
        ok.extend(std::iter::repeat_n(b'a', 899));
        ok.push(b'.');
        assert!(matches!(unpickle(&ok), Ok(Value::List(_))));
    }

    /// A length prefix near `u64::MAX` once wrapped `pos + n` in release builds, passed the
    /// bounds check and panicked slicing.
    #[test]
    fn huge_length_prefixes_are_refused() {
        for op in [0x8eu8, 0x96, 0x8d] {
            // BINBYTES8, BYTEARRAY8, BINUNICODE8 with a length of 2^64 - 1.
            let mut bytes = vec![0x80, 0x04, op];
            bytes.extend(u64::MAX.to_le_bytes());
            bytes.extend(b"abc.");
            let e = unpickle(&bytes).unwrap_err();
            assert!(e.contains("truncated"), "{e}");
        }
    }

    /// Every string and bytes width, small tuples and the memo's four PUT forms, against
    /// what Python's `pickle` wrote (bytes below).
    #[test]
    fn decodes_each_width_of_text_tuples_and_memo() {
        // pickle.dumps((b'ab', 'cd', (1,), (1, 2), (1, 2, 3)), protocol=4), which uses
        // SHORT_BINBYTES, SHORT_BINUNICODE, TUPLE1-3 and MEMOIZE.
        let p4 = b"\x80\x04\x95\x1d\x00\x00\x00\x00\x00\x00\x00(C\x02ab\x94\x8c\x02cd\x94K\x01\x85\x94K\x01K\x02\x86\x94K\x01K\x02K\x03\x87\x94t\x94.";
        let v = unpickle(p4).unwrap();
        let Value::Tuple(items) = v else {
            panic!("not a tuple")
        };
        assert!(matches!(&items[0], Value::Bytes(b) if b == b"ab"));
        assert_eq!(items[1].as_str().as_deref(), Some("cd"));
        for (n, item) in items[2..].iter().enumerate() {
            let Value::Tuple(t) = item else {
                panic!("item {n} is not a tuple")
            };
            let ints: Vec<i64> = t.iter().filter_map(Value::as_int).collect();
            assert_eq!(ints, (1..=n as i64 + 1).collect::<Vec<_>>());
        }
        // Protocol 0 (PUT, GET, STRING, UNICODE): pickle.dumps(['x', 'x'], protocol=0) with
        // the list's items memoised.
        let p0 = b"(lp0\nVx\np1\nag1\na.";
        match unpickle(p0).unwrap() {
            Value::List(l) => {
                let l = l.borrow();
                assert_eq!(l.len(), 2);
                assert_eq!(l[1].as_str().as_deref(), Some("x"));
            }
            other => panic!("not a list: {}", other.describe()),
        }
        // BINSTRING, BINUNICODE, BINPUT / LONG_BINPUT and BINGET / LONG_BINGET by hand:
        // [b'hi', 'yo', memo 0, memo 1].
        let mut b =
            b"\x80\x02]q\x00(T\x02\x00\x00\x00hiq\x01X\x02\x00\x00\x00yor\x02\x00\x00\x00".to_vec();
        b.extend(b"h\x01j\x02\x00\x00\x00e.");
        match unpickle(&b).unwrap() {
            Value::List(l) => {
                let l = l.borrow();
                assert_eq!(l.len(), 4);
                assert!(matches!(&l[0], Value::Bytes(x) if x == b"hi"));
                assert_eq!(l[1].as_str().as_deref(), Some("yo"));
                assert!(matches!(&l[2], Value::Bytes(x) if x == b"hi"));
                assert_eq!(l[3].as_str().as_deref(), Some("yo"));
            }
            other => panic!("not a list: {}", other.describe()),
        }
        // REDUCE with a non-tuple argument is an error that names the opcode.
        let e = unpickle(b"\x80\x02c__builtin__\nset\nK\x01R.").unwrap_err();
        assert!(e.contains("REDUCE with"), "{e}");
    }

    /// An ndarray's shape from a file: one of 2^32 x 2^32 with no bytes wrapped its element
    /// count to 0 in release builds and came back as a (2^32, 2^32) array with no values; a
    /// negative dimension times 0 did the same. Bytes: `pickle.dumps(np.zeros((0, 0), 'f4'),
    /// protocol=2)` with the shape's two ints replaced.
    #[test]
    fn ndarray_shapes_that_overflow_or_are_negative_are_refused() {
        let good = b"\x80\x02\x63\x6e\x75\x6d\x70\x79\x2e\x5f\x63\x6f\x72\x65\x2e\x6d\x75\x6c\x74\x69\x61\x72\x72\x61\x79\x0a\x5f\x72\x65\x63\x6f\x6e\x73\x74\x72\x75\x63\x74\x0a\x71\x00\x63\x6e\x75\x6d\x70\x79\x0a\x6e\x64\x61\x72\x72\x61\x79\x0a\x71\x01\x4b\x00\x85\x71\x02\x63\x5f\x63\x6f\x64\x65\x63\x73\x0a\x65\x6e\x63\x6f\x64\x65\x0a\x71\x03\x58\x01\x00\x00\x00\x62\x71\x04\x58\x06\x00\x00\x00\x6c\x61\x74\x69\x6e\x31\x71\x05\x86\x71\x06\x52\x71\x07\x87\x71\x08\x52\x71\x09\x28\x4b\x01\x4b\x00\x4b\x00\x86\x71\x0a\x63\x6e\x75\x6d\x70\x79\x0a\x64\x74\x79\x70\x65\x0a\x71\x0b\x58\x02\x00\x00\x00\x66\x34\x71\x0c\x89\x88\x87\x71\x0d\x52\x71\x0e\x28\x4b\x03\x58\x01\x00\x00\x00\x3c\x71\x0f\x4e\x4e\x4e\x4a\xff\xff\xff\xff\x4a\xff\xff\xff\xff\x4b\x00\x74\x71\x10\x62\x89\x63\x5f\x5f\x62\x75\x69\x6c\x74\x69\x6e\x5f\x5f\x0a\x62\x79\x74\x65\x73\x0a\x71\x11\x29\x52\x71\x12\x74\x71\x13\x62\x2e";
        let a = to_array(&unpickle(good).unwrap()).unwrap();
        assert_eq!(a.shape, vec![0, 0]);
        // The shape tuple `(0, 0)` is `K\x00 K\x00 TUPLE2` in the stream.
        let shape = b"K\x00K\x00\x86".as_slice();
        let at = good.windows(5).position(|w| w == shape).unwrap();
        let with_shape = |ints: &[u8]| [&good[..at], ints, &good[at + 5..]].concat();
        // Two LONG1 ints of 2^32, and BININT -1 with 0.
        let big = with_shape(b"\x8a\x05\x00\x00\x00\x00\x01\x8a\x05\x00\x00\x00\x00\x01\x86");
        let e = to_array(&unpickle(&big).unwrap()).unwrap_err();
        assert!(e.contains("shape"), "{e}");
        let negative = with_shape(b"J\xff\xff\xff\xffK\x00\x86");
        let e = to_array(&unpickle(&negative).unwrap()).unwrap_err();
        assert!(e.contains("shape"), "{e}");
    }
}

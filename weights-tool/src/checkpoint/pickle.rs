//! A safe, allow-list unpickler for `torch.save` pickles.
//!
//! It is a plain stack machine over an owned value model: nothing is ever
//! imported or called. GLOBAL only resolves names on a short allow-list, and
//! REDUCE only "calls" those by building inert values (dicts, storage and
//! tensor descriptors). Tensor data is not touched here; the caller decides
//! which tensors to materialise, so optimizer state costs nothing.
//!
//! Containers live in an arena and are referenced by index, because the pickle
//! memo shares them: a dict is memoised while still empty and filled later.
//!
//! Hostile input is bounded: every allocation the machine makes (stack, marks,
//! memo, containers, strings) is charged to [`MEMORY_BUDGET`], and nested tuples
//! are dropped iteratively, so a million-deep nesting cannot overflow the stack.

use std::collections::HashMap;
use std::ops::Deref;
use std::rc::Rc;

use super::CheckpointError;

/// Element types of the torch storage classes we can convert.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StorageDtype {
    F32,
    F64,
    F16,
    BF16,
    I64,
    I32,
    I16,
    I8,
    U8,
    Bool,
}

impl StorageDtype {
    fn from_class(name: &str) -> Option<Self> {
        Some(match name {
            "FloatStorage" => Self::F32,
            "DoubleStorage" => Self::F64,
            "HalfStorage" => Self::F16,
            "BFloat16Storage" => Self::BF16,
            "LongStorage" => Self::I64,
            "IntStorage" => Self::I32,
            "ShortStorage" => Self::I16,
            "CharStorage" => Self::I8,
            "ByteStorage" => Self::U8,
            "BoolStorage" => Self::Bool,
            _ => return None,
        })
    }

    pub fn size(self) -> usize {
        match self {
            Self::F64 | Self::I64 => 8,
            Self::F32 | Self::I32 => 4,
            Self::F16 | Self::BF16 | Self::I16 => 2,
            Self::I8 | Self::U8 | Self::Bool => 1,
        }
    }

    pub fn is_float(self) -> bool {
        matches!(self, Self::F32 | Self::F64 | Self::F16 | Self::BF16)
    }
}

/// The allow-listed callables.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Global {
    OrderedDict,
    RebuildTensorV2,
    RebuildParameter,
    RebuildParameterWithState,
    StorageClass(StorageDtype),
}

fn resolve_global(module: &str, name: &str) -> Result<Global, CheckpointError> {
    let g = match (module, name) {
        ("collections", "OrderedDict") => Some(Global::OrderedDict),
        ("torch._utils", "_rebuild_tensor_v2") => Some(Global::RebuildTensorV2),
        ("torch._utils", "_rebuild_parameter") => Some(Global::RebuildParameter),
        ("torch._utils", "_rebuild_parameter_with_state") => {
            Some(Global::RebuildParameterWithState)
        }
        ("torch", class) => StorageDtype::from_class(class).map(Global::StorageClass),
        _ => None,
    };
    g.ok_or_else(|| CheckpointError::ForbiddenGlobal {
        module: module.to_owned(),
        name: name.to_owned(),
    })
}

/// A storage named by a persistent id: `('storage', class, key, location, numel)`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StorageRef {
    pub key: String,
    pub dtype: StorageDtype,
    pub numel: u64,
}

/// What `_rebuild_tensor_v2` was asked to build; bounds are checked on use.
#[derive(Debug, Clone)]
pub struct TensorRef {
    pub storage: Rc<StorageRef>,
    pub offset: u64,
    pub size: Vec<u64>,
    pub stride: Vec<u64>,
}

#[derive(Debug, Clone)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    /// An integer wider than 64 bits: kept only so that such values can be skipped.
    BigInt,
    #[allow(dead_code)] // only read through Debug
    Float(f64),
    Str(Rc<str>),
    Bytes(Rc<[u8]>),
    Tuple(Tup),
    /// Index into [`Unpickled::objects`].
    List(usize),
    /// Index into [`Unpickled::objects`].
    Dict(usize),
    Global(Global),
    Storage(Rc<StorageRef>),
    Tensor(Rc<TensorRef>),
}

/// A tuple's items, shared (the memo may hold the same tuple several times).
#[derive(Debug, Clone)]
pub struct Tup(Rc<[Value]>);

impl Tup {
    fn new(items: Vec<Value>) -> Self {
        Tup(Rc::from(items))
    }
}

impl Deref for Tup {
    type Target = [Value];
    fn deref(&self) -> &[Value] {
        &self.0
    }
}

impl Drop for Tup {
    /// Iterative: the derived drop recurses once per nesting level, and a 1 MB
    /// pickle can nest a million tuples (a stack overflow aborts the process).
    fn drop(&mut self) {
        let mut pending: Vec<Rc<[Value]>> = Vec::new();
        detach_children(&mut self.0, &mut pending);
        while let Some(mut rc) = pending.pop() {
            detach_children(&mut rc, &mut pending);
            // `rc` drops here with no tuple left inside it.
        }
    }
}

/// Moves the tuples directly inside `rc` (when no one else shares it) to `out`.
fn detach_children(rc: &mut Rc<[Value]>, out: &mut Vec<Rc<[Value]>>) {
    if let Some(items) = Rc::get_mut(rc) {
        for v in items.iter_mut() {
            if let Value::Tuple(t) = v {
                out.push(std::mem::replace(&mut t.0, Rc::from(Vec::new())));
            }
        }
    }
}

/// Bytes of values, containers, memo entries and strings one pickle may
/// allocate, counted as they are created (pops do not refund), and bytes of dict
/// keys hashed (once per insertion). Real state dicts need a few MB; a hostile one
/// is refused well before memory runs out or hashing takes seconds.
pub const MEMORY_BUDGET: u64 = 64 << 20;

/// Bytes charged per value slot (stack, list, tuple or dict entry).
const VALUE_BYTES: u64 = size_of::<Value>() as u64;

/// Hashable view of the key types that occur in practice, for SETITEM dedup.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
enum Key {
    None,
    Int(i64),
    Str(Rc<str>),
    Bytes(Rc<[u8]>),
}

fn key_of(v: &Value) -> Option<Key> {
    match v {
        Value::None => Some(Key::None),
        Value::Bool(b) => Some(Key::Int(*b as i64)), // Python: True == 1
        Value::Int(i) => Some(Key::Int(*i)),
        Value::Str(s) => Some(Key::Str(s.clone())),
        Value::Bytes(b) => Some(Key::Bytes(b.clone())),
        _ => None,
    }
}

#[derive(Debug, Default)]
pub struct Dict {
    pub items: Vec<(Value, Value)>,
    index: HashMap<Key, usize>,
}

impl Dict {
    fn insert(&mut self, k: Value, v: Value) {
        match key_of(&k) {
            Some(key) => match self.index.get(&key) {
                // Python keeps the first position and the last value.
                Some(&i) => self.items[i].1 = v,
                None => {
                    self.index.insert(key, self.items.len());
                    self.items.push((k, v));
                }
            },
            None => self.items.push((k, v)),
        }
    }

    pub fn get(&self, key: &str) -> Option<&Value> {
        let i = *self.index.get(&Key::Str(Rc::from(key)))?;
        Some(&self.items[i].1)
    }
}

#[derive(Debug)]
pub enum Obj {
    List(Vec<Value>),
    Dict(Dict),
}

/// The result of unpickling: the root value plus the container arena.
#[derive(Debug)]
pub struct Unpickled {
    pub root: Value,
    pub objects: Vec<Obj>,
}

impl Unpickled {
    pub fn as_dict(&self, v: &Value) -> Option<&Dict> {
        match v {
            Value::Dict(i) => match self.objects.get(*i) {
                Some(Obj::Dict(d)) => Some(d),
                _ => None,
            },
            _ => None,
        }
    }
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    marks: Vec<usize>,
    memo: HashMap<u32, Value>,
    objects: Vec<Obj>,
    /// Offset of the opcode being executed, for error messages.
    op_at: usize,
    /// Bytes charged so far against [`MEMORY_BUDGET`].
    spent: u64,
}

/// Runs the pickle in `data` to its STOP opcode.
pub fn unpickle(data: &[u8]) -> Result<Unpickled, CheckpointError> {
    let mut m = Machine {
        data,
        pos: 0,
        stack: Vec::new(),
        marks: Vec::new(),
        memo: HashMap::new(),
        objects: Vec::new(),
        op_at: 0,
        spent: 0,
    };
    let root = m.run()?;
    Ok(Unpickled {
        root,
        objects: m.objects,
    })
}

impl<'a> Machine<'a> {
    fn err(&self, msg: impl Into<String>) -> CheckpointError {
        CheckpointError::Pickle {
            offset: self.op_at,
            msg: msg.into(),
        }
    }

    /// Charges `bytes` against the budget before the allocation is made.
    fn charge(&mut self, bytes: u64) -> Result<(), CheckpointError> {
        self.spent = self.spent.saturating_add(bytes);
        if self.spent > MEMORY_BUDGET {
            return Err(CheckpointError::PickleBudget {
                offset: self.op_at,
                limit: MEMORY_BUDGET,
            });
        }
        Ok(())
    }

    /// Charges `n` values.
    fn charge_values(&mut self, n: usize) -> Result<(), CheckpointError> {
        self.charge((n as u64).saturating_mul(VALUE_BYTES))
    }

    /// Pushes a value onto the stack (charged).
    fn push(&mut self, v: Value) -> Result<(), CheckpointError> {
        self.charge_values(1)?;
        self.stack.push(v);
        Ok(())
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8], CheckpointError> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len());
        match end {
            Some(end) => {
                let s = &self.data[self.pos..end];
                self.pos = end;
                Ok(s)
            }
            None => Err(self.err("pickle truncated")),
        }
    }

    fn u8(&mut self) -> Result<u8, CheckpointError> {
        Ok(self.take(1)?[0])
    }

    fn arr<const N: usize>(&mut self) -> Result<[u8; N], CheckpointError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    /// Length prefixes are checked against the remaining input before any allocation.
    fn len_u64(&mut self, n: u64) -> Result<usize, CheckpointError> {
        let remaining = (self.data.len() - self.pos) as u64;
        if n > remaining {
            return Err(self.err("length prefix runs past the end of the pickle"));
        }
        Ok(n as usize)
    }

    fn line(&mut self) -> Result<&'a str, CheckpointError> {
        let rest = &self.data[self.pos..];
        let n = rest
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| self.err("unterminated GLOBAL"))?;
        let s =
            std::str::from_utf8(&rest[..n]).map_err(|_| self.err("GLOBAL name is not UTF-8"))?;
        self.pos += n + 1;
        Ok(s)
    }

    fn utf8(&mut self, b: &[u8]) -> Result<Value, CheckpointError> {
        self.charge(b.len() as u64)?;
        let s = std::str::from_utf8(b).map_err(|_| self.err("string is not UTF-8"))?;
        Ok(Value::Str(Rc::from(s)))
    }

    fn pop(&mut self) -> Result<Value, CheckpointError> {
        self.stack.pop().ok_or_else(|| self.err("stack underflow"))
    }

    fn top(&mut self) -> Result<&mut Value, CheckpointError> {
        let op_at = self.op_at;
        self.stack.last_mut().ok_or(CheckpointError::Pickle {
            offset: op_at,
            msg: "stack underflow".into(),
        })
    }

    /// Pops everything above the most recent MARK.
    fn pop_mark(&mut self) -> Result<Vec<Value>, CheckpointError> {
        let m = self.marks.pop().ok_or_else(|| self.err("MARK missing"))?;
        if m > self.stack.len() {
            return Err(self.err("MARK below stack bottom"));
        }
        Ok(self.stack.split_off(m))
    }

    fn new_obj(&mut self, o: Obj) -> Result<usize, CheckpointError> {
        self.charge(size_of::<Obj>() as u64)?;
        self.objects.push(o);
        Ok(self.objects.len() - 1)
    }

    /// A new tuple of `items` (charged: the items are copied into a new allocation).
    fn tuple(&mut self, items: Vec<Value>) -> Result<Value, CheckpointError> {
        self.charge_values(items.len() + 1)?;
        Ok(Value::Tuple(Tup::new(items)))
    }

    fn memo_put(&mut self, idx: u32) -> Result<(), CheckpointError> {
        let v = self
            .stack
            .last()
            .cloned()
            .ok_or_else(|| self.err("memoising an empty stack"))?;
        self.charge(VALUE_BYTES + 16)?; // value, key and hash-table overhead
        self.memo.insert(idx, v);
        Ok(())
    }

    fn memo_get(&mut self, idx: u32) -> Result<(), CheckpointError> {
        let v = self
            .memo
            .get(&idx)
            .cloned()
            .ok_or_else(|| self.err(format!("memo key {idx} not set")))?;
        self.push(v)
    }

    fn list_mut(&mut self, target: &Value) -> Result<&mut Vec<Value>, CheckpointError> {
        let op_at = self.op_at;
        match target {
            Value::List(i) => match self.objects.get_mut(*i) {
                Some(Obj::List(l)) => Ok(l),
                _ => Err(CheckpointError::Pickle {
                    offset: op_at,
                    msg: "bad list reference".into(),
                }),
            },
            _ => Err(CheckpointError::Pickle {
                offset: op_at,
                msg: "APPEND target is not a list".into(),
            }),
        }
    }

    fn dict_mut(&mut self, target: &Value) -> Result<&mut Dict, CheckpointError> {
        let op_at = self.op_at;
        match target {
            Value::Dict(i) => match self.objects.get_mut(*i) {
                Some(Obj::Dict(d)) => Ok(d),
                _ => Err(CheckpointError::Pickle {
                    offset: op_at,
                    msg: "bad dict reference".into(),
                }),
            },
            _ => Err(CheckpointError::Pickle {
                offset: op_at,
                msg: "SETITEM target is not a dict".into(),
            }),
        }
    }

    fn append(&mut self, items: Vec<Value>) -> Result<(), CheckpointError> {
        self.charge_values(items.len())?;
        let target = self.top()?.clone();
        self.list_mut(&target)?.extend(items);
        Ok(())
    }

    fn set_items(&mut self, items: Vec<Value>) -> Result<(), CheckpointError> {
        if !items.len().is_multiple_of(2) {
            return Err(self.err("SETITEMS with an odd number of values"));
        }
        // two values, the hash key and its index entry per item; and the bytes hashed: a
        // key is hashed at every insertion, so DUPs of one long string key would otherwise
        // cost (copies x length) of work for a few bytes of input each
        let hashed = items.iter().step_by(2).fold(0u64, |n, k| {
            n.saturating_add(match k {
                Value::Str(s) => s.len() as u64,
                Value::Bytes(b) => b.len() as u64,
                _ => 0,
            })
        });
        self.charge((items.len() as u64).saturating_mul(2 * VALUE_BYTES))?;
        self.charge(hashed)?;
        let target = self.top()?.clone();
        let d = self.dict_mut(&target)?;
        let mut it = items.into_iter();
        while let (Some(k), Some(v)) = (it.next(), it.next()) {
            d.insert(k, v);
        }
        Ok(())
    }

    fn int_from_le(&self, b: &[u8]) -> Value {
        // Two's complement, little endian; wider than i64 only if it does not sign-extend.
        if b.is_empty() {
            return Value::Int(0);
        }
        let neg = b[b.len() - 1] & 0x80 != 0;
        let fill = if neg { 0xFF } else { 0 };
        if b.len() > 8 && b[8..].iter().any(|&x| x != fill) {
            return Value::BigInt;
        }
        let mut a = [fill; 8];
        let n = b.len().min(8);
        a[..n].copy_from_slice(&b[..n]);
        let v = i64::from_le_bytes(a);
        if b.len() > 8 && (v < 0) != neg {
            return Value::BigInt;
        }
        Value::Int(v)
    }

    fn run(&mut self) -> Result<Value, CheckpointError> {
        loop {
            self.op_at = self.pos;
            let op = self.u8()?;
            match op {
                0x80 => {
                    // PROTO
                    let p = self.u8()?;
                    if p > 5 {
                        return Err(self.err(format!("unsupported pickle protocol {p}")));
                    }
                }
                0x95 => {
                    // FRAME: framing is advisory; the opcodes inside are read as usual.
                    self.take(8)?;
                }
                b'.' => {
                    let v = self.pop()?;
                    return Ok(v);
                }
                b'(' => {
                    self.charge(8)?;
                    self.marks.push(self.stack.len());
                }
                b'0' => {
                    self.pop()?;
                }
                b'1' => {
                    self.pop_mark()?;
                }
                b'2' => {
                    let v = self.top()?.clone();
                    self.push(v)?;
                }
                b'}' => {
                    let i = self.new_obj(Obj::Dict(Dict::default()))?;
                    self.push(Value::Dict(i))?;
                }
                b']' | 0x8f => {
                    // EMPTY_LIST, EMPTY_SET (a set is kept as a list: order is irrelevant to us)
                    let i = self.new_obj(Obj::List(Vec::new()))?;
                    self.push(Value::List(i))?;
                }
                b')' => {
                    let t = self.tuple(Vec::new())?;
                    self.push(t)?;
                }
                b'X' => {
                    let n = u32::from_le_bytes(self.arr()?) as u64;
                    let n = self.len_u64(n)?;
                    let b = self.take(n)?;
                    let v = self.utf8(b)?;
                    self.push(v)?;
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?;
                    let v = self.utf8(b)?;
                    self.push(v)?;
                }
                0x8d => {
                    let n = u64::from_le_bytes(self.arr()?);
                    let n = self.len_u64(n)?;
                    let b = self.take(n)?;
                    let v = self.utf8(b)?;
                    self.push(v)?;
                }
                b'C' | b'B' | 0x8e | 0x96 => {
                    // SHORT_BINBYTES, BINBYTES, BINBYTES8, BYTEARRAY8
                    let n = match op {
                        b'C' => self.u8()? as u64,
                        b'B' => u32::from_le_bytes(self.arr()?) as u64,
                        _ => u64::from_le_bytes(self.arr()?),
                    };
                    let n = self.len_u64(n)?;
                    let b = self.take(n)?;
                    self.charge(b.len() as u64)?;
                    self.push(Value::Bytes(Rc::from(b)))?;
                }
                b'J' => {
                    let v = i32::from_le_bytes(self.arr()?);
                    self.push(Value::Int(v.into()))?;
                }
                b'K' => {
                    let v = self.u8()?;
                    self.push(Value::Int(v.into()))?;
                }
                b'M' => {
                    let v = u16::from_le_bytes(self.arr()?);
                    self.push(Value::Int(v.into()))?;
                }
                0x8a | 0x8b => {
                    // LONG1, LONG4
                    let n = if op == 0x8a {
                        self.u8()? as u64
                    } else {
                        let n = i32::from_le_bytes(self.arr()?);
                        u64::try_from(n).map_err(|_| self.err("negative LONG4 length"))?
                    };
                    let n = self.len_u64(n)?;
                    let b = self.take(n)?;
                    let v = self.int_from_le(b);
                    self.push(v)?;
                }
                b'G' => {
                    let v = f64::from_be_bytes(self.arr()?);
                    self.push(Value::Float(v))?;
                }
                0x88 => self.push(Value::Bool(true))?,
                0x89 => self.push(Value::Bool(false))?,
                b'N' => self.push(Value::None)?,
                b't' => {
                    let items = self.pop_mark()?;
                    let t = self.tuple(items)?;
                    self.push(t)?;
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    if self.stack.len() < n {
                        return Err(self.err("stack underflow"));
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    let t = self.tuple(items)?;
                    self.push(t)?;
                }
                b'l' => {
                    let items = self.pop_mark()?;
                    let i = self.new_obj(Obj::List(items))?;
                    self.push(Value::List(i))?;
                }
                0x91 => {
                    // FROZENSET
                    let items = self.pop_mark()?;
                    let t = self.tuple(items)?;
                    self.push(t)?;
                }
                b'a' => {
                    let v = self.pop()?;
                    self.append(vec![v])?;
                }
                b'e' | 0x90 => {
                    // APPENDS, ADDITEMS
                    let items = self.pop_mark()?;
                    self.append(items)?;
                }
                b'd' => {
                    let items = self.pop_mark()?;
                    let i = self.new_obj(Obj::Dict(Dict::default()))?;
                    self.push(Value::Dict(i))?;
                    self.set_items(items)?;
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    self.set_items(vec![k, v])?;
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    self.set_items(items)?;
                }
                b'q' => {
                    let i = self.u8()?;
                    self.memo_put(i.into())?;
                }
                b'r' => {
                    let i = u32::from_le_bytes(self.arr()?);
                    self.memo_put(i)?;
                }
                0x94 => {
                    let i =
                        u32::try_from(self.memo.len()).map_err(|_| self.err("memo overflow"))?;
                    self.memo_put(i)?;
                }
                b'h' => {
                    let i = self.u8()?;
                    self.memo_get(i.into())?;
                }
                b'j' => {
                    let i = u32::from_le_bytes(self.arr()?);
                    self.memo_get(i)?;
                }
                b'c' => {
                    let module = self.line()?;
                    let name = self.line()?;
                    let g = resolve_global(module, name)?;
                    self.push(Value::Global(g))?;
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    let (Value::Str(module), Value::Str(name)) = (module, name) else {
                        return Err(self.err("STACK_GLOBAL needs two strings"));
                    };
                    let g = resolve_global(&module, &name)?;
                    self.push(Value::Global(g))?;
                }
                b'R' => {
                    let args = self.pop()?;
                    let func = self.pop()?;
                    let v = self.call(func, args)?;
                    self.push(v)?;
                }
                0x81 => {
                    // NEWOBJ: cls.__new__(cls, *args); only dicts can be created this way.
                    let _args = self.pop()?;
                    let cls = self.pop()?;
                    let v = self.new_instance(cls)?;
                    self.push(v)?;
                }
                0x92 => {
                    // NEWOBJ_EX
                    let _kwargs = self.pop()?;
                    let _args = self.pop()?;
                    let cls = self.pop()?;
                    let v = self.new_instance(cls)?;
                    self.push(v)?;
                }
                b'b' => {
                    let _state = self.pop()?;
                    // Only the state dict's `_metadata` attribute arrives this way; it is unused.
                    match self.top()? {
                        Value::Dict(_) => {}
                        _ => return Err(self.err("BUILD is only supported on dicts")),
                    }
                }
                b'Q' => {
                    let pid = self.pop()?;
                    let v = self.persistent_load(pid)?;
                    self.push(v)?;
                }
                _ => {
                    return Err(CheckpointError::UnsupportedOpcode {
                        opcode: op,
                        offset: self.op_at,
                    })
                }
            }
        }
    }

    fn new_instance(&mut self, cls: Value) -> Result<Value, CheckpointError> {
        match cls {
            Value::Global(Global::OrderedDict) => {
                let i = self.new_obj(Obj::Dict(Dict::default()))?;
                Ok(Value::Dict(i))
            }
            _ => Err(self.err("NEWOBJ of a class other than OrderedDict")),
        }
    }

    fn persistent_load(&self, pid: Value) -> Result<Value, CheckpointError> {
        let Value::Tuple(t) = pid else {
            return Err(self.err("persistent id is not a tuple"));
        };
        match &t[..] {
            [Value::Str(tag), Value::Global(Global::StorageClass(dtype)), Value::Str(key), Value::Str(_location), Value::Int(numel)]
                if &**tag == "storage" =>
            {
                let numel = u64::try_from(*numel).map_err(|_| self.err("negative storage size"))?;
                Ok(Value::Storage(Rc::new(StorageRef { key: key.to_string(), dtype: *dtype, numel })))
            }
            _ => Err(self.err("unsupported persistent id (expected ('storage', <torch *Storage>, key, location, numel))")),
        }
    }

    fn call(&mut self, func: Value, args: Value) -> Result<Value, CheckpointError> {
        let Value::Tuple(args) = args else {
            return Err(self.err("REDUCE arguments are not a tuple"));
        };
        let Value::Global(g) = func else {
            return Err(self.err("REDUCE of a value that is not an allowed global"));
        };
        match g {
            Global::OrderedDict => {
                if !args.is_empty() {
                    return Err(self.err("OrderedDict(...) with arguments is not supported"));
                }
                let i = self.new_obj(Obj::Dict(Dict::default()))?;
                Ok(Value::Dict(i))
            }
            Global::RebuildTensorV2 => self.rebuild_tensor(&args),
            Global::RebuildParameter | Global::RebuildParameterWithState => {
                let want = if g == Global::RebuildParameter { 3 } else { 4 };
                match &args[..] {
                    [t @ Value::Tensor(_), ..] if args.len() == want => Ok(t.clone()),
                    _ => Err(self.err("bad _rebuild_parameter arguments")),
                }
            }
            Global::StorageClass(_) => Err(self.err("storage classes cannot be called")),
        }
    }

    fn dims(&self, v: &Value, what: &str) -> Result<Vec<u64>, CheckpointError> {
        let Value::Tuple(t) = v else {
            return Err(self.err(format!("tensor {what} is not a tuple")));
        };
        t.iter()
            .map(|d| match d {
                Value::Int(i) => {
                    u64::try_from(*i).map_err(|_| self.err(format!("negative tensor {what}")))
                }
                _ => Err(self.err(format!("tensor {what} holds a non-integer"))),
            })
            .collect()
    }

    /// `_rebuild_tensor_v2(storage, storage_offset, size, stride, requires_grad, backward_hooks[, metadata])`
    fn rebuild_tensor(&self, args: &[Value]) -> Result<Value, CheckpointError> {
        if !(6..=7).contains(&args.len()) {
            return Err(self.err(format!(
                "_rebuild_tensor_v2 takes 6 or 7 arguments, got {}",
                args.len()
            )));
        }
        let Value::Storage(storage) = &args[0] else {
            return Err(self.err("_rebuild_tensor_v2: first argument is not a storage"));
        };
        let Value::Int(offset) = args[1] else {
            return Err(self.err("_rebuild_tensor_v2: storage offset is not an integer"));
        };
        let offset = u64::try_from(offset).map_err(|_| self.err("negative storage offset"))?;
        let size = self.dims(&args[2], "size")?;
        let stride = self.dims(&args[3], "stride")?;
        if size.len() != stride.len() {
            return Err(self.err("tensor size and stride differ in length"));
        }
        Ok(Value::Tensor(Rc::new(TensorRef {
            storage: storage.clone(),
            offset,
            size,
            stride,
        })))
    }
}

//! Loading a model into caller storage, its configurations and its arena size.

use core::ffi::c_void;
use core::mem::{align_of, size_of};

use structformer_runtime::{Model, NetworkKind, RunError};

use crate::ptr::{get, put, slice};
use crate::status::{status_of, Fail, SfStatus};
use crate::types::{config_out, SfNetworkConfig, SF_NETWORK_POSE, SF_NETWORK_SELECTION};

/// A loaded model (opaque). It lives in caller storage and borrows the model bytes; it owns
/// nothing, so there is no free function: the storage may be reused once no call uses it.
pub struct SfModel {
    pub(crate) model: Model<'static>,
}

pub(crate) fn kind(k: u32) -> Result<NetworkKind, Fail> {
    match k {
        SF_NETWORK_SELECTION => Ok(NetworkKind::Selection),
        SF_NETWORK_POSE => Ok(NetworkKind::Pose),
        _ => Err(SfStatus::InvalidArgument.into()),
    }
}

/// Bytes of model storage that suffice on every target (`sf_model_storage_size()` is at
/// most this; a build where it would be more fails to compile), for a static buffer:
/// `static _Alignas(SF_MODEL_STORAGE_ALIGN) uint8_t storage[SF_MODEL_STORAGE_SIZE];`.
/// Fixed, with room above the real size, so that firmware built against this header keeps
/// working with a later library whose model grows a little.
pub const SF_MODEL_STORAGE_SIZE: usize = 24_576;
/// Alignment (bytes) that suffices for the model storage on every target
/// (`sf_model_storage_align()` is at most this).
pub const SF_MODEL_STORAGE_ALIGN: usize = 8;

const _: () = assert!(
    size_of::<SfModel>() <= SF_MODEL_STORAGE_SIZE,
    "SF_MODEL_STORAGE_SIZE is too small for SfModel"
);
const _: () = assert!(
    align_of::<SfModel>() <= SF_MODEL_STORAGE_ALIGN,
    "SF_MODEL_STORAGE_ALIGN is too small for SfModel"
);

/// Bytes of storage `sf_model_load` needs for one model (at most `SF_MODEL_STORAGE_SIZE`).
#[no_mangle]
pub extern "C" fn sf_model_storage_size() -> usize {
    size_of::<SfModel>()
}

/// Alignment (bytes) the model storage must have (at most `SF_MODEL_STORAGE_ALIGN`).
#[no_mangle]
pub extern "C" fn sf_model_storage_align() -> usize {
    align_of::<SfModel>()
}

/// Parses and checks a `.sfw` model (magic, version, CRC, every tensor's shape, bounds and
/// alignment) and places the loaded model in `storage`; `*model` then points into
/// `storage`. Nothing is copied: `bytes` must be 4-byte aligned and stay valid and unchanged
/// while the model is used. On failure `*model` is set to null (when `model` is not null).
///
/// # Safety
/// `bytes` valid for `len` bytes, `storage` for `storage_len` writable bytes, `model` for
/// one pointer write; each may be null (then `SF_STATUS_NULL_POINTER`).
#[no_mangle]
pub unsafe extern "C" fn sf_model_load(
    bytes: *const u8,
    len: usize,
    storage: *mut c_void,
    storage_len: usize,
    model: *mut *const SfModel,
) -> i32 {
    if !model.is_null() {
        // SAFETY: non-null, writable by contract.
        unsafe { model.write(core::ptr::null()) };
    }
    status_of((|| {
        if bytes.is_null() || storage.is_null() || model.is_null() {
            return Err(SfStatus::NullPointer.into());
        }
        let slot = storage.cast::<SfModel>();
        if storage_len < size_of::<SfModel>() || !slot.is_aligned() {
            return Err(SfStatus::BadStorage.into());
        }
        // SAFETY: `bytes` is valid for `len` bytes and outlives the model by contract.
        let b: &'static [u8] = unsafe { slice(bytes, len) }?;
        let m = Model::load(b)?;
        // SAFETY: `slot` is non-null, aligned and large enough (checked above); writable by
        // contract. `SfModel` has no drop glue, so overwriting old contents leaks nothing.
        unsafe { slot.write(SfModel { model: m }) };
        // SAFETY: checked non-null above.
        unsafe { model.write(slot) };
        Ok(())
    })())
}

/// Configuration of the model's `kind` network (`SF_NETWORK_SELECTION` / `SF_NETWORK_POSE`);
/// `SF_STATUS_WRONG_NETWORK` if the file has none.
///
/// # Safety
/// `model` from `sf_model_load`; `out` valid for one write. Either may be null.
#[no_mangle]
pub unsafe extern "C" fn sf_model_config(
    model: *const SfModel,
    kind: u32,
    out: *mut SfNetworkConfig,
) -> i32 {
    status_of((|| {
        // SAFETY: contract.
        let m = unsafe { get(model) }?;
        let k = self::kind(kind)?;
        let c = match k {
            NetworkKind::Selection => m.model.selection_config(),
            NetworkKind::Pose => m.model.pose_config(),
        }
        .ok_or(RunError::WrongNetwork { wanted: k })?;
        // SAFETY: contract.
        unsafe { put(out, config_out(c)) }
    })())
}

/// Bytes of arena that suffice for every call on this model (any alignment), or 0 if
/// `model` is null.
///
/// # Safety
/// `model` is null or from `sf_model_load`.
#[no_mangle]
pub unsafe extern "C" fn sf_model_arena_bytes(model: *const SfModel) -> usize {
    // SAFETY: contract.
    match unsafe { get(model) } {
        Ok(m) => m.model.arena_bytes(),
        Err(_) => 0,
    }
}

/// Bytes of arena with room to decode `batch` pose samples together (1 to 8; larger values
/// count as 8), for `sf_rearrange_best` and sampled pose calls: a call uses the largest
/// batch its arena holds and reads each decoder weight once per step for the batch. The
/// results are the same bits with any arena of at least `sf_model_arena_bytes`. 0 if
/// `model` is null.
///
/// # Safety
/// `model` is null or from `sf_model_load`.
#[no_mangle]
pub unsafe extern "C" fn sf_model_arena_bytes_batched(
    model: *const SfModel,
    batch: usize,
) -> usize {
    // SAFETY: contract.
    match unsafe { get(model) } {
        Ok(m) => m.model.arena_bytes_batched(batch),
        Err(_) => 0,
    }
}

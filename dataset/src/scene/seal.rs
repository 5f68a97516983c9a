//! The checksum seal: a CRC32 of everything after the 512-byte user block, written in it and
//! verified before HDF5 parses the file, so a damaged file is refused with its path.

use super::*;

/// Bytes before the HDF5 file proper (its "user block", which HDF5 and h5py skip): our
/// checksum of everything after it.
pub(super) const USER_BLOCK: usize = 512;
pub(super) const SEAL_MAGIC: &[u8] = b"hgbench scene crc32 ";
pub(super) const HDF5_SIGNATURE: &[u8] = b"\x89HDF\r\n\x1a\n";

/// The file's first bytes, up to the user block's size.
pub(super) fn head(path: &Path) -> Result<Vec<u8>> {
    use std::io::Read;
    let mut head = Vec::with_capacity(USER_BLOCK);
    std::fs::File::open(path)
        .and_then(|f| f.take(USER_BLOCK as u64).read_to_end(&mut head))
        .map_err(io_at(path))?;
    Ok(head)
}

/// The CRC32 of everything after the user block, and the file's length: streamed, so a scene
/// that `SceneReader` reads a few frames at a time is never held in memory whole.
pub(super) fn crc_and_length(path: &Path) -> Result<(u32, u64)> {
    use std::io::{Read, Seek};
    let mut file = std::fs::File::open(path).map_err(io_at(path))?;
    let length = file.metadata().map_err(io_at(path))?.len();
    // Past the end of a file shorter than the block, the read finds nothing: the empty hash.
    file.seek(std::io::SeekFrom::Start(USER_BLOCK as u64))
        .map_err(io_at(path))?;
    let (mut hasher, mut buf) = (crc32fast::Hasher::new(), vec![0u8; 1 << 20]);
    loop {
        match file.read(&mut buf).map_err(io_at(path))? {
            0 => return Ok((hasher.finalize(), length)),
            n => hasher.update(&buf[..n]),
        }
    }
}

/// Writes the checksum of the file after its user block, and the file's length, into the
/// user block: `hgbench scene crc32 <8 hex digits> <bytes>\n`.
pub(super) fn seal(path: &Path) -> Result<()> {
    use std::io::Write;
    let (crc, length) = crc_and_length(path)?;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .map_err(io_at(path))?;
    let seal = format!("{crc:08x} {length}\n");
    f.write_all(&[SEAL_MAGIC, seal.as_bytes()].concat())
        .map_err(io_at(path))?;
    f.sync_all().map_err(io_at(path))
}

/// A damaged file is refused here, before HDF5 parses it: HDF5 itself can spin forever on
/// some corrupted heaps (found by the fuzz test: a flipped byte in a string attribute's global
/// heap hung `H5HG__cache_heap_deserialize`). Files written before the seal (no user block) are
/// read unchecked.
pub(super) fn verify_seal(path: &Path) -> Result<()> {
    let head = head(path)?;
    if head.starts_with(HDF5_SIGNATURE) {
        return Ok(());
    }
    let seal = head.strip_prefix(SEAL_MAGIC).and_then(|rest| {
        let end = rest.iter().take(40).position(|&b| b == b'\n')?;
        let (crc, len) = std::str::from_utf8(&rest[..end]).ok()?.split_once(' ')?;
        Some((u32::from_str_radix(crc, 16).ok()?, len.parse::<u64>().ok()?))
    });
    let Some((stored, length)) = seal else {
        return Err(invalid(
            path,
            "neither an HDF5 signature nor hgbench's checksum at the start: not a scene file, or a damaged one".into(),
        ));
    };
    let (computed, actual) = crc_and_length(path)?;
    if actual != length {
        return Err(invalid(
            path,
            format!("truncated or extended: {actual} bytes, written as {length}"),
        ));
    }
    if computed != stored {
        return Err(invalid(
            path,
            format!("damaged: its checksum is {stored:08x}, its contents hash to {computed:08x}"),
        ));
    }
    Ok(())
}

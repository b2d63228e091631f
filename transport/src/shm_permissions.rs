//! Who can open the iceoryx2 services on this host, and the check `guvsort serve` runs
//! before it opens them.
//!
//! iceoryx2 0.10 keeps a host's services in two places (Linux defaults):
//!
//! * its root directory, `/tmp/iceoryx2/` (`Config::global.root_path`): `services/`
//!   holds each service's static config (`iox2_<hash>.service`, type names and QoS),
//!   `nodes/` each process's node files; created mode 0750, files 0600;
//! * the shared-memory directory `/dev/shm/`: each service's dynamic config, the
//!   publishers' data segments and the event connections (`iox2_<hash>…`), 0600 — plus
//!   one node counter, `iox2_…_node.<version>.global_mgmt`, which iceoryx2 creates
//!   world-writable (0666) on purpose so that every user's nodes can count on it; it
//!   holds no data and names nothing.
//!
//! So, built without iceoryx2's `dev_permissions` feature (guvsort does not enable it),
//! only the user who created a service — and root — can open it: run the acquisition,
//! `serve` and the gate as one dedicated user. Nothing in iceoryx2 authenticates a
//! process beyond that.
//!
//! What could still let another user in, and what [`check`] refuses:
//!
//! * a directory of the root path (`/tmp/iceoryx2`, `services/`, `nodes/`) that others
//!   can write to, or that another user owns (`/tmp` is world-writable: anyone can
//!   create `/tmp/iceoryx2` first and then swap service files under it);
//! * an iceoryx2 file there, or an `iox2_` file in the shared-memory directory, that
//!   group or others can write to (a build with `dev_permissions`, a `chmod`), except
//!   the node counter above;
//! * a file under the root path owned by another user; and, when `serve` runs as root,
//!   an `iox2_` shared-memory file owned by another user: root opens it whatever its
//!   mode, so a service created in advance by another user would be theirs to write.
//!   (A non-root `serve` cannot open another user's 0600 file at all: iceoryx2 fails.)
//!
//! Service files are named by a hash of the service name, so the check covers every
//! iceoryx2 file on the host, not only guvsort's: a world-writable file of another
//! iceoryx2 program also stops `serve`, with its path in the message.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};

use crate::TransportError;

/// iceoryx2's Linux shared-memory directory (`iceoryx2-pal-configuration`'s
/// `SHARED_MEMORY_DIRECTORY`).
pub const SHARED_MEMORY_DIR: &str = "/dev/shm";

/// The node counter iceoryx2 creates world-writable by design (see the module docs).
const WORLD_WRITABLE_BY_DESIGN: &str = ".global_mgmt";

/// iceoryx2's root directory and file-name prefix in this process's configuration.
pub fn iceoryx2_root_and_prefix() -> (PathBuf, String) {
    crate::iceoryx2::quiet_logs();
    let g = &iceoryx2::config::Config::global_config().global;
    (
        PathBuf::from(g.root_path().to_string()),
        g.prefix.to_string(),
    )
}

/// [`check_dirs`] on iceoryx2's directories, as this process would use them.
///
/// # Errors
///
/// [`TransportError::Config`] naming the first unsafe file or directory and why.
pub fn check() -> Result<(), TransportError> {
    let (root, prefix) = iceoryx2_root_and_prefix();
    // SAFETY: geteuid has no preconditions and cannot fail.
    let euid = unsafe { libc::geteuid() };
    check_dirs(&root, Path::new(SHARED_MEMORY_DIR), &prefix, euid)
}

fn unsafe_mode(mode: u32) -> bool {
    mode & 0o022 != 0
}

fn refuse(path: &Path, why: String) -> TransportError {
    TransportError::Config(format!(
        "iceoryx2 {}: {why}; another user could inject events or decisions through it (remove it, or fix its owner and mode, and start again; see guvsort_transport::shm_permissions)",
        path.display()
    ))
}

/// Checks `root` (iceoryx2's root directory, walked two levels deep) and the
/// `prefix`ed files of `shm` for what another user than `euid` could write.
///
/// # Errors
///
/// [`TransportError::Config`] naming the first unsafe path, its owner or mode.
pub fn check_dirs(root: &Path, shm: &Path, prefix: &str, euid: u32) -> Result<(), TransportError> {
    fn walk(dir: &Path, depth: usize, euid: u32) -> Result<(), TransportError> {
        let md = match std::fs::symlink_metadata(dir) {
            Ok(m) => m,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
            Err(e) => return Err(refuse(dir, format!("cannot be inspected ({e})"))),
        };
        check_one(dir, &md, euid, true)?;
        if !md.is_dir() || depth == 0 {
            return Ok(());
        }
        let entries =
            std::fs::read_dir(dir).map_err(|e| refuse(dir, format!("cannot be listed ({e})")))?;
        for entry in entries.flatten() {
            walk(&entry.path(), depth - 1, euid)?;
        }
        Ok(())
    }
    fn check_one(
        p: &Path,
        md: &std::fs::Metadata,
        euid: u32,
        owner_must_match: bool,
    ) -> Result<(), TransportError> {
        let mode = md.mode() & 0o7777;
        let kind = if md.is_dir() { "directory" } else { "file" };
        if md.file_type().is_symlink() {
            return Err(refuse(p, "is a symbolic link".into()));
        }
        let by_design = p
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.ends_with(WORLD_WRITABLE_BY_DESIGN));
        if unsafe_mode(mode) && !by_design {
            return Err(refuse(
                p,
                format!("{kind} is writable by group or others (mode {mode:04o})"),
            ));
        }
        if owner_must_match && md.uid() != euid && !by_design {
            return Err(refuse(
                p,
                format!(
                    "{kind} is owned by uid {}, not by this process's uid {euid}",
                    md.uid()
                ),
            ));
        }
        Ok(())
    }
    walk(root, 2, euid)?;
    let entries = match std::fs::read_dir(shm) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        Err(e) => return Err(refuse(shm, format!("cannot be listed ({e})"))),
    };
    for entry in entries.flatten() {
        if !entry.file_name().to_string_lossy().starts_with(prefix) {
            continue;
        }
        let p = entry.path();
        match std::fs::symlink_metadata(&p) {
            // Root opens any file whatever its mode: another user's file would be theirs.
            Ok(md) => check_one(&p, &md, euid, euid == 0)?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
            Err(e) => return Err(refuse(&p, format!("cannot be inspected ({e})"))),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt;

    fn chmod(p: &Path, mode: u32) {
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(mode)).unwrap();
    }

    /// A layout as iceoryx2 makes it passes; each way another user could write into it
    /// is refused with the path and the reason.
    #[test]
    fn writable_or_foreign_service_files_are_refused_by_path() {
        let dir = std::env::temp_dir().join(format!("guvsort-shm-perm-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let (root, shm) = (dir.join("iceoryx2"), dir.join("shm"));
        std::fs::create_dir_all(root.join("services")).unwrap();
        std::fs::create_dir_all(&shm).unwrap();
        chmod(&dir, 0o700);
        for d in [&root, &root.join("services")] {
            chmod(d, 0o750);
        }
        let svc = root.join("services/iox2_abc.service");
        std::fs::write(&svc, b"x").unwrap();
        chmod(&svc, 0o600);
        let data = shm.join("iox2_abc.data");
        std::fs::write(&data, b"x").unwrap();
        chmod(&data, 0o600);
        let counter = shm.join("iox2_def_node.0_10_0.global_mgmt");
        std::fs::write(&counter, b"x").unwrap();
        chmod(&counter, 0o666);
        let other = shm.join("someone-else");
        std::fs::write(&other, b"x").unwrap();
        chmod(&other, 0o666);
        // SAFETY: no preconditions.
        let me = unsafe { libc::geteuid() };
        let check = |euid| check_dirs(&root, &shm, "iox2_", euid);
        check(me).unwrap();

        chmod(&data, 0o622);
        let e = check(me).unwrap_err().to_string();
        assert!(
            e.contains(&data.display().to_string()) && e.contains("0622"),
            "{e}"
        );
        chmod(&data, 0o600);

        chmod(&svc, 0o660);
        let e = check(me).unwrap_err().to_string();
        assert!(
            e.contains("iox2_abc.service") && e.contains("group or others"),
            "{e}"
        );
        chmod(&svc, 0o600);

        chmod(&root.join("services"), 0o777);
        let e = check(me).unwrap_err().to_string();
        assert!(e.contains("services") && e.contains("directory"), "{e}");
        chmod(&root.join("services"), 0o750);

        // Owned by someone else (seen from another uid): the root path is refused.
        let e = check(me + 1).unwrap_err().to_string();
        assert!(
            e.contains(&root.display().to_string()) && e.contains("owned by uid"),
            "{e}"
        );

        // Running as root, another user's shared-memory file is refused; as that
        // user's neighbour it is not (it cannot be opened at all then).
        let as_root = if me == 0 {
            std::os::unix::fs::chown(&data, Some(54_321), None).unwrap();
            check(0)
        } else {
            check_dirs(&dir.join("absent"), &shm, "iox2_", 0)
        };
        let e = as_root.unwrap_err().to_string();
        assert!(
            e.contains("iox2_abc.data") && e.contains("owned by uid"),
            "{e}"
        );
        if me == 0 {
            // The same file does not stop a non-root serve (it could not open it).
            check_dirs(&dir.join("absent"), &shm, "iox2_", 1).unwrap();
            std::os::unix::fs::chown(&data, Some(0), None).unwrap();
        }
        check(me).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

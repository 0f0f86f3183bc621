//! Sessions left running by a server that died, recovered at start.

/// A session left running by a server that died (`kill -9`, power loss): its recording is
/// rewritten as a finished, indexed file with everything that reached the disk, and its events
/// go into the store. The session stays `interrupted`, with its data.
pub(super) fn recover(
    store: &dyn crate::store::SessionStore,
    dir: &std::path::Path,
    id: i64,
    file: &str,
) {
    let path = dir.join(file);
    if !path.is_file() {
        tracing::warn!(session = id, path = %path.display(), "an interrupted session has no recording");
        return;
    }
    match crate::recording::repair(&path) {
        Ok(r) => {
            tracing::warn!(session = id, path = %path.display(), repair = ?r, "a session left running by a server that stopped abruptly is marked interrupted; its recording is recovered")
        }
        Err(e) => {
            tracing::error!(session = id, error = %e, "an interrupted session's recording cannot be repaired");
            return;
        }
    }
    match crate::recording::read(&path) {
        Ok(rec) => {
            let first = rec.inputs.first().map_or(0, |i| i.t_ns);
            let last = rec.inputs.last().map_or(0, |i| i.t_ns);
            let duration_s = last.saturating_sub(first) as f64 * 1e-9;
            if let Err(e) = store.recover_session(id, duration_s, &rec.events) {
                tracing::error!(session = id, error = %e, "an interrupted session's events cannot be stored");
            }
        }
        Err(e) => {
            tracing::error!(session = id, error = %e, "an interrupted session's recording cannot be read")
        }
    }
}

//! Data parallelism over the machine's cores natively; sequential on wasm32 (no threads in a plain tab).

/// `f` over `items`, in order, split across the available cores.
pub(crate) fn map<T: Sync, R: Send, E: Send>(
    items: &[T],
    f: impl Fn(&T) -> Result<R, E> + Sync,
) -> Result<Vec<R>, E> {
    #[cfg(not(target_arch = "wasm32"))]
    {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        if threads > 1 && items.len() > 1 {
            let chunk = items.len().div_ceil(threads);
            let parts: Vec<Result<Vec<R>, E>> = std::thread::scope(|s| {
                let handles: Vec<_> = items
                    .chunks(chunk)
                    .map(|c| s.spawn(|| c.iter().map(&f).collect::<Result<Vec<R>, E>>()))
                    .collect();
                handles
                    .into_iter()
                    // A panicking worker is a bug in `f`: re-raise it on the caller's thread.
                    .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                    .collect()
            });
            let mut out = Vec::with_capacity(items.len());
            for p in parts {
                out.extend(p?);
            }
            return Ok(out);
        }
    }
    items.iter().map(f).collect()
}

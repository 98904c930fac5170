//! Progress bars on stderr for work of more than about two seconds (indicatif: hidden when
//! stderr is not a terminal).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

use indicatif::{ProgressBar, ProgressStyle};

/// Runs `work` with a counter it advances towards `total` `unit`s; with `shown`, a bar
/// follows the counter (updated five times a second from another thread, so the work only
/// counts).
pub fn with_bar<T>(
    total: u64,
    shown: bool,
    unit: &str,
    work: impl FnOnce(&Arc<AtomicU64>) -> T,
) -> T {
    let counter = Arc::new(AtomicU64::new(0));
    if !shown {
        return work(&counter);
    }
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{bar:40}} {{percent}}% of the {unit}, {{elapsed}} elapsed, eta {{eta}}"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let done = Arc::new(AtomicBool::new(false));
    let ticker = {
        let (counter, done, bar) = (counter.clone(), done.clone(), bar.clone());
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                bar.set_position(counter.load(Ordering::Relaxed));
                std::thread::sleep(std::time::Duration::from_millis(200));
            }
            bar.finish_and_clear();
        })
    };
    let out = work(&counter);
    done.store(true, Ordering::Relaxed);
    let _ = ticker.join();
    out
}

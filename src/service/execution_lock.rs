//! One judgement at a time per execution in this process: two Monitor streams (a reconnect
//! while the old stream is still open) or concurrent REST calls naming one execution take
//! turns, so each judges on the session the previous one left. Across processes sharing the
//! database the store's conditional write (`Store::insert_decision`'s expected observation
//! count) does the same job.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

type Key = (String, String);

/// The per-execution locks, created on first use and dropped when nobody holds or waits.
#[derive(Default)]
pub struct ExecutionLocks {
    map: Mutex<HashMap<Key, Arc<tokio::sync::Mutex<()>>>>,
}

/// Held while one observation of an execution is judged and stored.
pub struct ExecutionGuard<'a> {
    locks: &'a ExecutionLocks,
    key: Key,
    mutex: Arc<tokio::sync::Mutex<()>>,
    guard: Option<tokio::sync::OwnedMutexGuard<()>>,
}

impl ExecutionLocks {
    /// Waits for execution `execution` of job `job`.
    pub async fn lock(&self, job: &str, execution: &str) -> ExecutionGuard<'_> {
        let key = (job.to_string(), execution.to_string());
        let mutex = {
            let mut map = self.map.lock().expect("execution locks");
            map.entry(key.clone()).or_default().clone()
        };
        let guard = mutex.clone().lock_owned().await;
        ExecutionGuard {
            locks: self,
            key,
            mutex,
            guard: Some(guard),
        }
    }

    /// Executions with a holder or a waiter (for tests).
    pub fn held(&self) -> usize {
        self.map.lock().expect("execution locks").len()
    }
}

impl Drop for ExecutionGuard<'_> {
    fn drop(&mut self) {
        self.guard.take();
        let mut map = self.locks.map.lock().expect("execution locks");
        // Clones are taken only under the map's lock: the map's and ours are the last two.
        if Arc::strong_count(&self.mutex) == 2 {
            map.remove(&self.key);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test]
    async fn holders_of_one_execution_take_turns_and_the_lock_is_dropped_after() {
        let locks = Arc::new(ExecutionLocks::default());
        let order = Arc::new(Mutex::new(Vec::new()));
        let g = locks.lock("j", "e").await;
        let (l2, o2) = (locks.clone(), order.clone());
        let waiter = tokio::spawn(async move {
            let _g = l2.lock("j", "e").await;
            o2.lock().unwrap().push("second");
        });
        // Another execution is not held up.
        let other = locks.lock("j", "f").await;
        drop(other);
        tokio::task::yield_now().await;
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
        order.lock().unwrap().push("first");
        assert_eq!(
            locks.held(),
            1,
            "`e` is held and waited for; `f` was dropped"
        );
        drop(g);
        waiter.await.unwrap();
        assert_eq!(*order.lock().unwrap(), vec!["first", "second"]);
        assert_eq!(locks.held(), 0);
    }
}

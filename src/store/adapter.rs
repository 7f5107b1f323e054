//! The one implementation of the [`JobStore`](super::JobStore) trait's boxing, shared by the adapters.

/// The [`JobStore`] impl of an adapter whose inherent async methods (`ping_db`, `submit_job`, `get_job`, ...)
/// carry the operations: the trait's boxing and argument copying, written once for every adapter. Items after
/// the backend (e.g. `wakeups`) are added to the impl as they are.
macro_rules! impl_job_store {
    ($store:ty, $backend:expr $(, $extra:item)* $(,)?) => {
        impl $crate::store::JobStore for $store {
            fn backend(&self) -> $crate::store::Backend {
                $backend
            }
            fn ping(&self) -> $crate::store::StoreFuture<'_, ()> {
                Box::pin(self.ping_db())
            }
            fn submit(&self, job: $crate::store::NewJob) -> $crate::store::StoreFuture<'_, $crate::store::Submitted> {
                Box::pin(self.submit_job(job))
            }
            fn get(&self, id: uuid::Uuid) -> $crate::store::StoreFuture<'_, Option<$crate::store::Job>> {
                Box::pin(self.get_job(id))
            }
            fn list(
                &self,
                before: Option<uuid::Uuid>,
                limit: u32,
                status: Option<$crate::store::JobStatus>,
                owner: Option<String>,
            ) -> $crate::store::StoreFuture<'_, $crate::store::JobPage> {
                Box::pin(async move { self.list_jobs(before, limit, status, owner.as_deref()).await })
            }
            fn cancel(&self, id: uuid::Uuid) -> $crate::store::StoreFuture<'_, Option<$crate::store::Job>> {
                Box::pin(self.cancel_job(id))
            }
            fn claim(
                &self,
                owner: &str,
                lease: std::time::Duration,
            ) -> $crate::store::StoreFuture<'_, Option<$crate::store::Claim>> {
                let owner = owner.to_string();
                Box::pin(async move { self.claim_job(&owner, lease).await })
            }
            fn heartbeat(
                &self,
                id: uuid::Uuid,
                attempt: u32,
                progress: f64,
                lease: std::time::Duration,
            ) -> $crate::store::StoreFuture<'_, $crate::store::Lease> {
                Box::pin(self.heartbeat_job(id, attempt, progress, lease))
            }
            fn complete(
                &self,
                id: uuid::Uuid,
                attempt: u32,
                result: &$crate::jobs::JobResult,
            ) -> $crate::store::StoreFuture<'_, bool> {
                let result = result.clone();
                Box::pin(async move { self.complete_job(id, attempt, &result).await })
            }
            fn fail(&self, id: uuid::Uuid, attempt: u32, error: &str) -> $crate::store::StoreFuture<'_, bool> {
                let error = error.to_string();
                Box::pin(async move {
                    self.finish_job(id, attempt, $crate::store::JobStatus::Failed, Some(&error)).await
                })
            }
            fn mark_cancelled(&self, id: uuid::Uuid, attempt: u32) -> $crate::store::StoreFuture<'_, bool> {
                Box::pin(self.finish_job(id, attempt, $crate::store::JobStatus::Cancelled, None))
            }
            fn requeue(&self, id: uuid::Uuid, attempt: u32) -> $crate::store::StoreFuture<'_, bool> {
                Box::pin(self.requeue_job(id, attempt))
            }
            fn reclaim(&self, which: $crate::store::Reclaim) -> $crate::store::StoreFuture<'_, u64> {
                Box::pin(self.reclaim_jobs(which))
            }
            fn delete(&self, id: uuid::Uuid) -> $crate::store::StoreFuture<'_, bool> {
                Box::pin(self.delete_job(id))
            }
            fn purge_finished(
                &self,
                before: chrono::DateTime<chrono::Utc>,
                limit: u32,
            ) -> $crate::store::StoreFuture<'_, u64> {
                Box::pin(self.purge_finished_jobs(before.timestamp_millis(), limit))
            }
            fn result(&self, id: uuid::Uuid) -> $crate::store::StoreFuture<'_, Option<$crate::jobs::JobResult>> {
                Box::pin(self.load_result(id))
            }
            fn counts(&self) -> $crate::store::StoreFuture<'_, $crate::store::Counts> {
                Box::pin(self.count_jobs())
            }
            fn plan_batches(
                &self,
                job: uuid::Uuid,
                attempt: u32,
                solver: u32,
                blocks: u64,
            ) -> $crate::store::StoreFuture<'_, bool> {
                Box::pin(self.plan_job_batches(job, attempt, solver, blocks))
            }
            fn claim_batch(
                &self,
                owner: &str,
                lease: std::time::Duration,
                job: Option<uuid::Uuid>,
            ) -> $crate::store::StoreFuture<'_, Option<$crate::store::BatchClaim>> {
                let owner = owner.to_string();
                Box::pin(async move { self.claim_job_batch(&owner, lease, job).await })
            }
            fn heartbeat_batch(
                &self,
                key: $crate::store::BatchKey,
                attempt: u32,
                lease: std::time::Duration,
            ) -> $crate::store::StoreFuture<'_, $crate::store::Lease> {
                Box::pin(self.heartbeat_job_batch(key, attempt, lease))
            }
            fn complete_batch(
                &self,
                key: $crate::store::BatchKey,
                attempt: u32,
                block: &$crate::uq::monte_carlo::Block,
            ) -> $crate::store::StoreFuture<'_, bool> {
                let data = $crate::store::codec::encode_block(block);
                Box::pin(async move { self.finish_job_batch(key, attempt, Ok(data)).await })
            }
            fn complete_point(
                &self,
                key: $crate::store::BatchKey,
                attempt: u32,
                point: &$crate::jobs::PointResult,
            ) -> $crate::store::StoreFuture<'_, bool> {
                let data = $crate::store::codec::encode_point(point);
                Box::pin(async move { self.finish_job_batch(key, attempt, Ok(data?)).await })
            }
            fn fail_batch(
                &self,
                key: $crate::store::BatchKey,
                attempt: u32,
                error: &str,
            ) -> $crate::store::StoreFuture<'_, bool> {
                let error = error.to_string();
                Box::pin(async move { self.finish_job_batch(key, attempt, Err(&error)).await })
            }
            fn release_batch(&self, key: $crate::store::BatchKey, attempt: u32) -> $crate::store::StoreFuture<'_, bool> {
                Box::pin(self.release_job_batch(key, attempt))
            }
            fn batch_summary(
                &self,
                job: uuid::Uuid,
                solver: u32,
            ) -> $crate::store::StoreFuture<'_, $crate::store::BatchSummary> {
                Box::pin(self.summarize_batches(job, solver))
            }
            fn batch_block(
                &self,
                key: $crate::store::BatchKey,
            ) -> $crate::store::StoreFuture<'_, Option<$crate::uq::monte_carlo::Block>> {
                Box::pin(async move {
                    self.load_batch_data(key).await?.map(|d| $crate::store::codec::decode_block(&d)).transpose()
                })
            }
            fn batch_point(
                &self,
                key: $crate::store::BatchKey,
            ) -> $crate::store::StoreFuture<'_, Option<$crate::jobs::PointResult>> {
                Box::pin(async move {
                    self.load_batch_data(key).await?.map(|d| $crate::store::codec::decode_point(&d)).transpose()
                })
            }
            fn create_token(&self, token: $crate::store::NewToken) -> $crate::store::StoreFuture<'_, ()> {
                Box::pin(self.insert_token(token))
            }
            fn tokens(&self) -> $crate::store::StoreFuture<'_, Vec<$crate::store::Token>> {
                Box::pin(self.list_tokens())
            }
            fn find_token(&self, hash: &str) -> $crate::store::StoreFuture<'_, Option<$crate::store::Token>> {
                let hash = hash.to_string();
                Box::pin(async move { self.find_token_by_hash(&hash).await })
            }
            fn revoke_tokens(&self, name: &str, handle: Option<&str>) -> $crate::store::StoreFuture<'_, u64> {
                let (name, handle) = (name.to_string(), handle.map(str::to_string));
                Box::pin(async move { self.revoke_named_tokens(&name, handle.as_deref()).await })
            }
            $($extra)*
        }
    };
}

//! The dashboard's routes (`/` and `/assets/*`); a stub until the dashboard lands.

/// The dashboard's router, merged into the service's.
pub fn router<S: Clone + Send + Sync + 'static>() -> axum::Router<S> {
    axum::Router::new()
}

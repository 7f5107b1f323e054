//! API tokens in the store: a token is a principal's name, a role and the SHA-256 of its secret (never the
//! secret), with its creation, expiry and revocation times. Written once for both engines, as `common.rs` is:
//! each adapter passes its SQL text ([`TokenSql`]).

use chrono::{DateTime, Utc};
use sqlx::{ColumnIndex, Database, Decode, Encode, Executor, IntoArguments, Pool, Row, Type};

use super::{from_ms, now_ms, StoreError};
use crate::auth::Role;

/// A token to store.
#[derive(Debug, Clone)]
pub struct NewToken {
    /// The principal it acts for.
    pub name: String,
    /// What it may do.
    pub role: Role,
    /// The secret's hash ([`crate::auth::Secret::hash`]).
    pub hash: String,
    /// When it stops working; never when `None`.
    pub expires_at: Option<DateTime<Utc>>,
}

/// A stored token, as `gearuq token list` shows it and authentication checks it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Token {
    /// The secret's hash.
    pub hash: String,
    /// The principal.
    pub name: String,
    /// Its role.
    pub role: Role,
    /// When it was made.
    pub created_at: DateTime<Utc>,
    /// When it stops working.
    pub expires_at: Option<DateTime<Utc>>,
    /// When it was revoked.
    pub revoked_at: Option<DateTime<Utc>>,
}

impl Token {
    /// Whether the token authenticates a request at `now`: not revoked, not expired.
    pub fn is_live(&self, now: DateTime<Utc>) -> bool {
        self.revoked_at.is_none() && self.expires_at.is_none_or(|e| e > now)
    }

    /// A short public handle of the token for listings: the first 12 hex digits of its hash (which tell
    /// nothing of the secret).
    pub fn handle(&self) -> &str {
        &self.hash[..self.hash.len().min(12)]
    }
}

/// The token statements in an engine's SQL; each binds as its doc says.
pub(super) struct TokenSql {
    /// Inserts `(hash, name, role, created_at, expires_at)`, binds 1 to 5.
    pub insert: &'static str,
    /// Every token, oldest first.
    pub list: &'static str,
    /// The token of hash bind 1.
    pub find: &'static str,
    /// Sets `revoked_at` bind 1 on the live tokens of name bind 2 (only the one whose handle is bind 3 unless
    /// it is NULL).
    pub revoke: &'static str,
}

/// Stores a new token.
pub(super) async fn insert<DB>(pool: &Pool<DB>, sql: &TokenSql, token: NewToken) -> Result<(), StoreError>
where
    DB: Database,
    for<'c> &'c Pool<DB>: Executor<'c, Database = DB>,
    for<'q> DB::Arguments<'q>: IntoArguments<'q, DB>,
    for<'s> &'s str: Encode<'s, DB> + Type<DB>,
    i64: for<'s> Encode<'s, DB> + Type<DB>,
    Option<i64>: for<'s> Encode<'s, DB>,
{
    sqlx::query(sql.insert)
        .bind(token.hash.as_str())
        .bind(token.name.as_str())
        .bind(token.role.as_str())
        .bind(now_ms())
        .bind(token.expires_at.map(|t| t.timestamp_millis()))
        .execute(pool)
        .await
        .map_err(|e| match e {
            sqlx::Error::Database(d) if d.is_unique_violation() => StoreError::TokenExists,
            e => StoreError::Database(e),
        })?;
    Ok(())
}

/// Every token.
pub(super) async fn list<DB>(pool: &Pool<DB>, sql: &TokenSql) -> Result<Vec<Token>, StoreError>
where
    DB: Database,
    for<'c> &'c Pool<DB>: Executor<'c, Database = DB>,
    for<'q> DB::Arguments<'q>: IntoArguments<'q, DB>,
    i64: for<'r> Decode<'r, DB> + Type<DB>,
    String: for<'r> Decode<'r, DB> + Type<DB>,
    usize: ColumnIndex<DB::Row>,
{
    let rows = sqlx::query(sql.list).fetch_all(pool).await?;
    rows.iter().map(token_from_row::<DB>).collect()
}

/// The token whose secret hashes to `hash`.
pub(super) async fn find<DB>(pool: &Pool<DB>, sql: &TokenSql, hash: &str) -> Result<Option<Token>, StoreError>
where
    DB: Database,
    for<'c> &'c Pool<DB>: Executor<'c, Database = DB>,
    for<'q> DB::Arguments<'q>: IntoArguments<'q, DB>,
    for<'s> &'s str: Encode<'s, DB> + Type<DB>,
    i64: for<'r> Decode<'r, DB> + Type<DB>,
    String: for<'r> Decode<'r, DB> + Type<DB>,
    usize: ColumnIndex<DB::Row>,
{
    let row = sqlx::query(sql.find).bind(hash).fetch_optional(pool).await?;
    row.as_ref().map(token_from_row::<DB>).transpose()
}

/// Revokes every live token of `name` (or only the one of `handle`); returns how many.
pub(super) async fn revoke<DB>(
    pool: &Pool<DB>,
    sql: &TokenSql,
    name: &str,
    handle: Option<&str>,
) -> Result<u64, StoreError>
where
    DB: super::common::Engine,
    for<'c> &'c Pool<DB>: Executor<'c, Database = DB>,
    for<'q> DB::Arguments<'q>: IntoArguments<'q, DB>,
    for<'s> &'s str: Encode<'s, DB> + Type<DB>,
    for<'s> Option<&'s str>: Encode<'s, DB>,
    i64: for<'s> Encode<'s, DB> + Type<DB>,
{
    let done = sqlx::query(sql.revoke).bind(now_ms()).bind(name).bind(handle).execute(pool).await?;
    Ok(DB::rows_affected(&done))
}

fn token_from_row<DB>(row: &DB::Row) -> Result<Token, StoreError>
where
    DB: Database,
    i64: for<'r> Decode<'r, DB> + Type<DB>,
    String: for<'r> Decode<'r, DB> + Type<DB>,
    usize: ColumnIndex<DB::Row>,
{
    let role: String = row.try_get(2)?;
    Ok(Token {
        hash: row.try_get(0)?,
        name: row.try_get(1)?,
        role: Role::parse(&role).ok_or_else(|| StoreError::Corrupt(format!("token role {role:?}")))?,
        created_at: from_ms(row.try_get(3)?),
        expires_at: row.try_get::<Option<i64>, _>(4)?.map(from_ms),
        revoked_at: row.try_get::<Option<i64>, _>(5)?.map(from_ms),
    })
}

/// SQLite's token statements (writes go through the single writer).
const SQLITE: TokenSql = TokenSql {
    insert: "INSERT INTO tokens (hash, name, role, created_at, expires_at) VALUES (?1, ?2, ?3, ?4, ?5)",
    list: "SELECT hash, name, role, created_at, expires_at, revoked_at FROM tokens ORDER BY created_at, name",
    find: "SELECT hash, name, role, created_at, expires_at, revoked_at FROM tokens WHERE hash = ?1",
    revoke: "UPDATE tokens SET revoked_at = ?1 WHERE name = ?2 AND revoked_at IS NULL
             AND (?3 IS NULL OR substr(hash, 1, 12) = ?3)",
};

/// PostgreSQL's token statements.
const POSTGRES: TokenSql = TokenSql {
    insert: "INSERT INTO tokens (hash, name, role, created_at, expires_at) VALUES ($1, $2, $3, $4, $5)",
    list: "SELECT hash, name, role, created_at, expires_at, revoked_at FROM tokens ORDER BY created_at, name",
    find: "SELECT hash, name, role, created_at, expires_at, revoked_at FROM tokens WHERE hash = $1",
    revoke: "UPDATE tokens SET revoked_at = $1 WHERE name = $2 AND revoked_at IS NULL
             AND ($3::text IS NULL OR substr(hash, 1, 12) = $3)",
};

/// The adapters' token operations, as `impl_job_store!` calls them.
macro_rules! token_methods {
    ($store:ty, $sql:expr, $write:ident, $read:ident) => {
        impl $store {
            pub(super) async fn insert_token(&self, token: NewToken) -> Result<(), StoreError> {
                insert(&self.$write, &$sql, token).await
            }
            pub(super) async fn list_tokens(&self) -> Result<Vec<Token>, StoreError> {
                list(&self.$read, &$sql).await
            }
            pub(super) async fn find_token_by_hash(&self, hash: &str) -> Result<Option<Token>, StoreError> {
                find(&self.$read, &$sql, hash).await
            }
            pub(super) async fn revoke_named_tokens(
                &self,
                name: &str,
                handle: Option<&str>,
            ) -> Result<u64, StoreError> {
                revoke(&self.$write, &$sql, name, handle).await
            }
        }
    };
}

token_methods!(super::SqliteStore, SQLITE, writer, reader);
token_methods!(super::PostgresStore, POSTGRES, pool, pool);

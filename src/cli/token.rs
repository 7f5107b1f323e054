//! `gearuq token create|list|revoke`: the API tokens of `serve --auth token`, in the service's database.

use std::process::ExitCode;

use clap::{Args, Subcommand};

use crate::auth::{valid_name, Role, Secret};
use crate::store::NewToken;

/// Options of `gearuq token`.
#[derive(Debug, Args)]
pub struct TokenArgs {
    /// Database URL of the service whose tokens these are.
    #[arg(long, env = "GEARUQ_DATABASE_URL", default_value = "sqlite://gearuq.db", global = true)]
    database_url: String,
    #[command(subcommand)]
    command: TokenCommand,
}

#[derive(Debug, Subcommand)]
enum TokenCommand {
    /// Make a token; its secret is printed once, alone on the last line of standard output.
    Create {
        /// The principal it acts for (1 to 64 of A-Z a-z 0-9 . _ - @); several tokens may share one.
        #[arg(long)]
        name: String,
        /// What it may do: read its principal's jobs, also submit/cancel/delete them, or everything.
        #[arg(long, value_enum)]
        role: Role,
        /// Days until it stops working (default: never).
        #[arg(long)]
        expires_days: Option<u32>,
    },
    /// List every token (never a secret): principal, role, handle, created, expires, state.
    List,
    /// Revoke every live token of a principal at once (its jobs stay), or only one with --handle.
    Revoke {
        /// The principal.
        name: String,
        /// Only the token with this handle (from `gearuq token list`): rotation without a gap.
        #[arg(long)]
        handle: Option<String>,
    },
}

/// Runs a `gearuq token` command.
pub fn run(args: TokenArgs) -> ExitCode {
    let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().build() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: cannot start the runtime: {e}");
            return ExitCode::from(1);
        }
    };
    match runtime.block_on(execute(args)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(1)
        }
    }
}

async fn execute(args: TokenArgs) -> Result<(), String> {
    let store = crate::store::open(&args.database_url).await.map_err(|e| e.to_string())?;
    match args.command {
        TokenCommand::Create { name, role, expires_days } => {
            if !valid_name(&name) {
                return Err(format!("--name {name:?}: use 1 to 64 of A-Z a-z 0-9 . _ - @"));
            }
            let secret = Secret::generate().map_err(|e| format!("no random source: {e}"))?;
            let expires_at = expires_days.map(|d| chrono::Utc::now() + chrono::Duration::days(d.into()));
            let token = NewToken { name: name.clone(), role, hash: secret.hash(), expires_at };
            store.create_token(token).await.map_err(|e| e.to_string())?;
            let until = expires_at.map_or("never expires".to_string(), |t| format!("expires {}", t.to_rfc3339()));
            println!("token for {name} (role {}, {until}); it is shown only this once:", role.as_str());
            println!("{}", secret.expose());
        }
        TokenCommand::List => {
            let now = chrono::Utc::now();
            println!("{:<24} {:<9} {:<12} {:<20} {:<20} state", "name", "role", "handle", "created", "expires");
            let day = |t: chrono::DateTime<chrono::Utc>| t.format("%Y-%m-%dT%H:%MZ").to_string();
            for t in store.tokens().await.map_err(|e| e.to_string())? {
                let state = match (t.revoked_at, t.is_live(now)) {
                    (Some(r), _) => format!("revoked {}", day(r)),
                    (None, true) => "live".to_string(),
                    (None, false) => "expired".to_string(),
                };
                let expires = t.expires_at.map_or("never".to_string(), day);
                println!(
                    "{:<24} {:<9} {:<12} {:<20} {:<20} {state}",
                    t.name,
                    t.role.as_str(),
                    t.handle(),
                    day(t.created_at),
                    expires
                );
            }
        }
        TokenCommand::Revoke { name, handle } => {
            let n = store.revoke_tokens(&name, handle.as_deref()).await.map_err(|e| e.to_string())?;
            if n == 0 {
                let which = handle.map_or(String::new(), |h| format!(" with handle {h}"));
                return Err(format!("{name} has no live token{which}"));
            }
            println!("revoked {n} token{} of {name}", if n == 1 { "" } else { "s" });
        }
    }
    Ok(())
}

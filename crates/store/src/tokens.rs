//! API tokens: 256-bit random secrets, stored only as their SHA-256, with scopes.

use std::fmt;
use std::str::FromStr;

use base64::Engine;
use rand::RngCore;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use sqlx::Row;
use subtle::ConstantTimeEq;
use utoipa::ToSchema;
use uuid::Uuid;

use crate::model::Timestamp;
use crate::{Store, StoreError, now_ms};

/// What a token may do. Scopes are ordered: `upload` includes `read`, `admin` includes both.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize, ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Scope {
    /// Read metadata and download media.
    Read,
    /// Create and change archive content: sessions, takes, cameras, uploads.
    Upload,
    /// Everything, including deletes, tokens and the audit log.
    Admin,
}

impl fmt::Display for Scope {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Self::Read => "read",
            Self::Upload => "upload",
            Self::Admin => "admin",
        })
    }
}

impl FromStr for Scope {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "read" => Ok(Self::Read),
            "upload" => Ok(Self::Upload),
            "admin" => Ok(Self::Admin),
            other => Err(format!(
                "unknown scope `{other}`: expected read, upload or admin"
            )),
        }
    }
}

/// A token as listed: never its secret.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Token {
    pub id: Uuid,
    pub name: String,
    pub scopes: Vec<Scope>,
    pub created_at: Timestamp,
    pub revoked_at: Option<Timestamp>,
}

impl Token {
    /// Whether this token may act with `required` scope.
    pub fn grants(&self, required: Scope) -> bool {
        self.revoked_at.is_none() && self.scopes.iter().any(|s| *s >= required)
    }
}

/// A token's secret, shown once at creation. `Debug` does not print it.
#[derive(Clone)]
pub struct TokenSecret(String);

impl TokenSecret {
    pub fn expose(&self) -> &str {
        &self.0
    }
}

impl fmt::Debug for TokenSecret {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("TokenSecret(***)")
    }
}

/// A freshly created token and its secret.
#[derive(Debug, Clone)]
pub struct NewToken {
    pub token: Token,
    pub secret: TokenSecret,
}

/// Prefix of every secret, so leaked tokens are easy to recognise and grep for.
const PREFIX: &str = "orc_";

fn hash_secret(secret: &str) -> String {
    hex::encode(Sha256::digest(secret.as_bytes()))
}

fn parse_scopes(s: &str) -> Result<Vec<Scope>, StoreError> {
    s.split(',')
        .filter(|p| !p.is_empty())
        .map(|p| {
            p.parse().map_err(|e: String| StoreError::Corrupt {
                table: "tokens",
                detail: e,
            })
        })
        .collect()
}

fn token_from_row(row: &sqlx::any::AnyRow) -> Result<Token, StoreError> {
    let id: String = row.try_get("id")?;
    Ok(Token {
        id: Uuid::parse_str(&id).map_err(|e| StoreError::Corrupt {
            table: "tokens",
            detail: e.to_string(),
        })?,
        name: row.try_get("name")?,
        scopes: parse_scopes(&row.try_get::<String, _>("scopes")?)?,
        created_at: Timestamp(row.try_get("created_ms")?),
        revoked_at: row.try_get::<Option<i64>, _>("revoked_ms")?.map(Timestamp),
    })
}

impl Store {
    /// Creates a token with `scopes`; the secret is returned once and only its hash is kept.
    pub async fn create_token(
        &self,
        actor: &str,
        name: &str,
        scopes: &[Scope],
    ) -> Result<NewToken, StoreError> {
        let mut tx = self.begin_write().await?;
        let token = Self::create_token_tx(&mut tx, actor, name, scopes).await?;
        tx.commit().await?;
        Ok(token)
    }

    async fn create_token_tx(
        tx: &mut sqlx::Transaction<'static, sqlx::Any>,
        actor: &str,
        name: &str,
        scopes: &[Scope],
    ) -> Result<NewToken, StoreError> {
        if scopes.is_empty() {
            return Err(StoreError::invalid(
                "/scopes",
                "a token needs at least one scope",
            ));
        }
        if name.trim().is_empty() || name.len() > 200 || name.contains('\0') {
            return Err(StoreError::invalid(
                "/name",
                "must be 1 to 200 bytes, without NUL",
            ));
        }
        let mut scopes = scopes.to_vec();
        scopes.sort();
        scopes.dedup();
        let mut bytes = [0u8; 32];
        rand::rngs::OsRng.fill_bytes(&mut bytes);
        let secret = format!(
            "{PREFIX}{}",
            base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(bytes)
        );
        let id = Uuid::now_v7();
        let now = now_ms();
        let scope_text = scopes
            .iter()
            .map(Scope::to_string)
            .collect::<Vec<_>>()
            .join(",");
        sqlx::query(
            "INSERT INTO tokens (id, name, hash, scopes, created_ms) VALUES ($1, $2, $3, $4, $5)",
        )
        .bind(id.to_string())
        .bind(name)
        .bind(hash_secret(&secret))
        .bind(scope_text)
        .bind(now)
        .execute(&mut **tx)
        .await?;
        Self::audit(tx, actor, "create", "token", &id.to_string()).await?;
        Ok(NewToken {
            token: Token {
                id,
                name: name.to_owned(),
                scopes,
                created_at: Timestamp(now),
                revoked_at: None,
            },
            secret: TokenSecret(secret),
        })
    }

    /// Creates the first admin token if no token was ever issued by this store; returns it
    /// then, and `None` on every later call (also when several processes start at once).
    pub async fn bootstrap_admin_token(&self) -> Result<Option<NewToken>, StoreError> {
        let mut tx = self.begin_write().await?;
        let inserted = sqlx::query(
            "INSERT INTO store_meta (key, value) VALUES ('bootstrap_token', $1) ON CONFLICT (key) DO NOTHING",
        )
        .bind(now_ms().to_string())
        .execute(&mut *tx)
        .await?
        .rows_affected();
        if inserted == 0 {
            return Ok(None);
        }
        let existing: i64 = sqlx::query_scalar("SELECT COUNT(*) FROM tokens")
            .fetch_one(&mut *tx)
            .await?;
        let token = if existing == 0 {
            Some(Self::create_token_tx(&mut tx, "bootstrap", "first admin", &[Scope::Admin]).await?)
        } else {
            None
        };
        tx.commit().await?;
        Ok(token)
    }

    pub async fn list_tokens(&self) -> Result<Vec<Token>, StoreError> {
        let rows =
            sqlx::query("SELECT id, name, scopes, created_ms, revoked_ms FROM tokens ORDER BY id")
                .fetch_all(self.pool())
                .await?;
        rows.iter().map(token_from_row).collect()
    }

    /// Revokes a token; it stops working at once. Revoking twice keeps the first time.
    pub async fn revoke_token(&self, actor: &str, id: Uuid) -> Result<Token, StoreError> {
        let mut tx = self.begin_write().await?;
        let n =
            sqlx::query("UPDATE tokens SET revoked_ms = COALESCE(revoked_ms, $1) WHERE id = $2")
                .bind(now_ms())
                .bind(id.to_string())
                .execute(&mut *tx)
                .await?
                .rows_affected();
        if n == 0 {
            return Err(StoreError::NotFound {
                entity: "token",
                id: id.to_string(),
            });
        }
        Self::audit(&mut tx, actor, "revoke", "token", &id.to_string()).await?;
        let row = sqlx::query(
            "SELECT id, name, scopes, created_ms, revoked_ms FROM tokens WHERE id = $1",
        )
        .bind(id.to_string())
        .fetch_one(&mut *tx)
        .await?;
        tx.commit().await?;
        token_from_row(&row)
    }

    /// The live token whose secret is `secret`, if any. The lookup goes by the secret's hash;
    /// the stored hash is then compared in constant time as a second line of defence.
    pub async fn authenticate(&self, secret: &str) -> Result<Option<Token>, StoreError> {
        if !secret.starts_with(PREFIX) || secret.len() > 100 {
            return Ok(None);
        }
        let hash = hash_secret(secret);
        let row = sqlx::query(
            "SELECT id, name, hash, scopes, created_ms, revoked_ms FROM tokens WHERE hash = $1",
        )
        .bind(&hash)
        .fetch_optional(self.pool())
        .await?;
        let Some(row) = row else { return Ok(None) };
        let stored: String = row.try_get("hash")?;
        if !bool::from(stored.as_bytes().ct_eq(hash.as_bytes())) {
            return Ok(None);
        }
        let token = token_from_row(&row)?;
        Ok(token.revoked_at.is_none().then_some(token))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scopes_are_ordered() {
        let t = |scopes: Vec<Scope>| Token {
            id: Uuid::nil(),
            name: "t".into(),
            scopes,
            created_at: Timestamp(0),
            revoked_at: None,
        };
        assert!(t(vec![Scope::Upload]).grants(Scope::Read));
        assert!(!t(vec![Scope::Upload]).grants(Scope::Admin));
        assert!(t(vec![Scope::Admin]).grants(Scope::Upload));
        assert!(!t(vec![Scope::Read]).grants(Scope::Upload));
        let mut revoked = t(vec![Scope::Admin]);
        revoked.revoked_at = Some(Timestamp(1));
        assert!(!revoked.grants(Scope::Read));
    }

    #[test]
    fn secret_debug_is_redacted() {
        assert_eq!(
            format!("{:?}", TokenSecret("orc_x".into())),
            "TokenSecret(***)"
        );
    }
}

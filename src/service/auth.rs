//! Bearer-token authentication with roles, shared by REST and gRPC: `submit` (jobs, batches,
//! molds, cancel), `cell` (execution: plans, stages, monitoring), `read` (every read). Every role
//! may read. With no tokens configured, everything is allowed and the listeners bind loopback.

use serde::{Deserialize, Serialize};

/// What a token may do.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    Submit,
    Cell,
    Read,
}

impl Role {
    pub fn parse(s: &str) -> Option<Role> {
        match s {
            "submit" => Some(Role::Submit),
            "cell" => Some(Role::Cell),
            "read" => Some(Role::Read),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Role::Submit => "submit",
            Role::Cell => "cell",
            Role::Read => "read",
        }
    }
}

/// One configured token.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TokenConfig {
    pub token: String,
    pub roles: Vec<Role>,
    /// Who holds it (for the log).
    #[serde(default)]
    pub name: Option<String>,
}

/// What an operation needs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Access {
    /// Any valid token.
    Read,
    /// A token with this role.
    Role(Role),
}

/// Why a request was refused.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum AuthError {
    /// No `Authorization: Bearer …`, or an unknown token (401 / UNAUTHENTICATED).
    Unauthenticated(&'static str),
    /// A valid token without the role (403 / PERMISSION_DENIED).
    Forbidden(Role),
}

impl AuthError {
    pub fn message(&self) -> String {
        match self {
            AuthError::Unauthenticated(why) => why.to_string(),
            AuthError::Forbidden(r) => format!("this token lacks the `{}` role", r.name()),
        }
    }
}

/// The token table.
#[derive(Clone, Debug, Default)]
pub struct Auth {
    tokens: Vec<TokenConfig>,
}

/// Compares without an early exit on the first differing byte.
fn same(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |d, (x, y)| d | (x ^ y)) == 0
}

impl Auth {
    pub fn new(tokens: Vec<TokenConfig>) -> Self {
        Self { tokens }
    }

    /// Whether tokens are configured at all.
    pub fn enabled(&self) -> bool {
        !self.tokens.is_empty()
    }

    /// Checks an `Authorization` header value against `need`.
    pub fn check(&self, header: Option<&str>, need: Access) -> Result<(), AuthError> {
        if !self.enabled() {
            return Ok(());
        }
        let header = header.ok_or(AuthError::Unauthenticated(
            "missing `Authorization: Bearer <token>`",
        ))?;
        let token = header
            .strip_prefix("Bearer ")
            .or_else(|| header.strip_prefix("bearer "))
            .ok_or(AuthError::Unauthenticated(
                "the Authorization header must be `Bearer <token>`",
            ))?
            .trim();
        let found = self
            .tokens
            .iter()
            .find(|t| same(t.token.as_bytes(), token.as_bytes()))
            .ok_or(AuthError::Unauthenticated("unknown token"))?;
        match need {
            Access::Read => Ok(()),
            Access::Role(r) if found.roles.contains(&r) => Ok(()),
            Access::Role(r) => Err(AuthError::Forbidden(r)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn auth() -> Auth {
        Auth::new(vec![
            TokenConfig {
                token: "reader-token-0123456789".into(),
                roles: vec![Role::Read],
                name: None,
            },
            TokenConfig {
                token: "mes-token-0123456789".into(),
                roles: vec![Role::Submit, Role::Read],
                name: None,
            },
        ])
    }

    #[test]
    fn roles_and_tokens() {
        let a = auth();
        let sub = Access::Role(Role::Submit);
        assert!(a.check(Some("Bearer mes-token-0123456789"), sub).is_ok());
        assert_eq!(
            a.check(Some("Bearer reader-token-0123456789"), sub),
            Err(AuthError::Forbidden(Role::Submit))
        );
        assert!(
            a.check(Some("Bearer reader-token-0123456789"), Access::Read)
                .is_ok()
        );
        assert!(matches!(
            a.check(None, Access::Read),
            Err(AuthError::Unauthenticated(_))
        ));
        assert!(matches!(
            a.check(Some("Bearer nope"), Access::Read),
            Err(AuthError::Unauthenticated(_))
        ));
        assert!(matches!(
            a.check(Some("Basic abc"), Access::Read),
            Err(AuthError::Unauthenticated(_))
        ));
        assert!(Auth::default().check(None, sub).is_ok());
    }
}

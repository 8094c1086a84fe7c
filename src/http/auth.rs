//! Optional bearer-token auth (SPEC §6): the tokens file, constant-time lookup of a presented
//! token, and the middleware that tells every handler who is calling ([`Caller`]).
//!
//! The tokens file has one token per line, `name:secret` or `name:sha256:<64 hex digits>` (the
//! SHA-256 of the secret, for labs that do not want secrets on disk); blank lines and lines
//! starting with `#` are skipped. Secrets are hashed when the file is read and only the hashes
//! are kept; a presented token is hashed and compared with every stored hash in constant time.
//! A token's name is the owner of the jobs it creates: another name's jobs are not found.

use axum::extract::{FromRequestParts, Request, State};
use axum::http::request::Parts;
use axum::http::{HeaderValue, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use sha2::{Digest, Sha256};

use super::AppState;
use super::error::ApiError;

/// The shortest secret accepted in a tokens file.
pub const MIN_SECRET_CHARS: usize = 16;

/// The named token hashes of a tokens file.
#[derive(Clone, PartialEq, Eq)]
pub struct Tokens {
    entries: Vec<(String, [u8; 32])>,
}

impl std::fmt::Debug for Tokens {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let names: Vec<&str> = self.entries.iter().map(|(n, _)| n.as_str()).collect();
        f.debug_struct("Tokens").field("names", &names).finish()
    }
}

impl Tokens {
    /// Parse the text of a tokens file (module docs).
    ///
    /// # Errors
    /// A message naming the line at fault: a missing `:`, a bad name, a short secret, a bad
    /// hash, a repeated name or secret, or a file with no token at all.
    ///
    /// ```
    /// use avrecon::http::auth::Tokens;
    /// let tokens = Tokens::parse("# lab tokens\nalice:correct-horse-battery\n").unwrap();
    /// assert_eq!(tokens.identify("correct-horse-battery"), Some("alice"));
    /// assert_eq!(tokens.identify("wrong"), None);
    /// ```
    pub fn parse(text: &str) -> Result<Self, String> {
        let mut entries: Vec<(String, [u8; 32])> = Vec::new();
        for (number, line) in text.lines().enumerate().map(|(i, l)| (i + 1, l.trim())) {
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let Some((name, secret)) = line.split_once(':') else {
                return Err(format!("line {number}: expected name:secret"));
            };
            if name.is_empty()
                || name.len() > 64
                || !name.chars().all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
            {
                return Err(format!(
                    "line {number}: the name must be 1–64 characters of A–Z, a–z, 0–9, '-', '_', '.'"
                ));
            }
            let hash = match secret.strip_prefix("sha256:") {
                Some(hex) => parse_hash(hex)
                    .ok_or_else(|| format!("line {number}: sha256: needs 64 hex digits"))?,
                None if secret.chars().count() < MIN_SECRET_CHARS => {
                    return Err(format!(
                        "line {number}: the secret must be at least {MIN_SECRET_CHARS} characters"
                    ));
                }
                None => Sha256::digest(secret.as_bytes()).into(),
            };
            if entries.iter().any(|(n, h)| n == name || *h == hash) {
                return Err(format!("line {number}: the name or the secret is used twice"));
            }
            entries.push((name.to_owned(), hash));
        }
        if entries.is_empty() {
            return Err("the file holds no token".into());
        }
        Ok(Self { entries })
    }

    /// The name of the token `presented`, if it is one of ours. Every stored hash is compared,
    /// each in constant time, so the time taken tells nothing about which bytes matched.
    pub fn identify(&self, presented: &str) -> Option<&str> {
        let hash: [u8; 32] = Sha256::digest(presented.as_bytes()).into();
        let mut found = None;
        for (name, stored) in &self.entries {
            if constant_time_eq(stored, &hash) {
                found = Some(name.as_str());
            }
        }
        found
    }
}

fn parse_hash(hex: &str) -> Option<[u8; 32]> {
    if hex.len() != 64 {
        return None;
    }
    let mut out = [0u8; 32];
    for (i, byte) in out.iter_mut().enumerate() {
        *byte = u8::from_str_radix(hex.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// Equality of two hashes without an early exit.
fn constant_time_eq(a: &[u8; 32], b: &[u8; 32]) -> bool {
    let difference = a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y));
    std::hint::black_box(difference) == 0
}

/// Who is calling: the token's name with auth on, `""` (everyone) with auth off. Handlers take
/// it as an extractor and pass it to every job query, so a job of another caller is a 404.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Caller(pub String);

impl<S: Send + Sync> FromRequestParts<S> for Caller {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        // The middleware below runs for every route; without it (auth off) everyone is "".
        Ok(parts.extensions.get::<Caller>().cloned().unwrap_or(Caller(String::new())))
    }
}

/// Which paths need a token when auth is on.
fn needs_token(path: &str, state: &AppState) -> bool {
    let auth = &state.config.auth;
    match path {
        "/metrics" => !auth.metrics_public,
        "/healthz" | "/readyz" => !auth.health_public,
        _ => path == "/v1" || path.starts_with("/v1/"),
    }
}

/// Resolve the caller from `Authorization: Bearer …`; answer 401 where a token is needed and
/// missing or unknown.
pub async fn authenticate(
    State(state): State<AppState>,
    mut request: Request,
    next: Next,
) -> Response {
    let Some(tokens) = &state.config.auth.tokens else {
        request.extensions_mut().insert(Caller(String::new()));
        return next.run(request).await;
    };
    let presented = request
        .headers()
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.strip_prefix("Bearer ").or_else(|| v.strip_prefix("bearer ")))
        .map(str::trim);
    let caller = presented.and_then(|t| tokens.identify(t)).map(str::to_owned);
    let required = needs_token(request.uri().path(), &state);
    match caller {
        Some(name) => {
            request.extensions_mut().insert(Caller(name));
            next.run(request).await
        }
        None if required || presented.is_some() => {
            let detail = if presented.is_some() {
                "the bearer token is not known to this service"
            } else {
                "this service needs an Authorization: Bearer <token> header"
            };
            let mut response =
                ApiError::new(401, "unauthorized", "Authentication required", detail.to_owned())
                    .into_response();
            response.headers_mut().insert(
                header::WWW_AUTHENTICATE,
                HeaderValue::from_static("Bearer realm=\"avrecon\""),
            );
            response
        }
        None => next.run(request).await,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plain_and_hashed_secrets_identify_their_names() {
        let hashed = hex_of(&Sha256::digest(b"bob-secret-0123456789"));
        let text = format!("alice:alice-secret-012345\n\n# comment\nbob:sha256:{hashed}\n");
        let tokens = Tokens::parse(&text).expect("valid");
        assert_eq!(tokens.identify("alice-secret-012345"), Some("alice"));
        assert_eq!(tokens.identify("bob-secret-0123456789"), Some("bob"));
        assert_eq!(tokens.identify(&format!("sha256:{hashed}")), None, "the hash is not a token");
        assert_eq!(tokens.identify(""), None);
        assert!(!format!("{tokens:?}").contains("secret"), "Debug shows names only");
    }

    #[test]
    fn bad_files_name_the_line() {
        for (text, line) in [
            ("nocolon", "line 1"),
            ("a:short", "line 1"),
            ("ok:0123456789abcdef\nbad name:0123456789abcdef", "line 2"),
            ("a:sha256:zz", "line 1"),
            ("a:0123456789abcdef\na:fedcba9876543210", "line 2"),
            ("a:0123456789abcdef\nb:0123456789abcdef", "line 2"),
        ] {
            let e = Tokens::parse(text).expect_err(text);
            assert!(e.contains(line), "{text:?}: {e}");
        }
        assert!(Tokens::parse("# only comments\n").is_err());
    }

    #[test]
    fn constant_time_eq_is_equality() {
        let a = [7u8; 32];
        let mut b = a;
        assert!(constant_time_eq(&a, &b));
        b[31] ^= 1;
        assert!(!constant_time_eq(&a, &b));
    }

    fn hex_of(bytes: &[u8]) -> String {
        bytes.iter().map(|b| format!("{b:02x}")).collect()
    }
}

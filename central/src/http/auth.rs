//! Login, logout, the session middleware and CSRF. The cookie `nmt_central_session`
//! (HttpOnly, SameSite=Strict, Path=/, Secure behind TLS) carries a 256-bit token; central keeps
//! only its SHA-256. Every POST, PUT, PATCH and DELETE but the login carries `X-CSRF-Token`
//! equal to the session's.

use super::HttpState;
use super::error::{ApiError, ApiResult};
use crate::people::{self, Actor};
use axum::Json;
use axum::body::Bytes;
use axum::extract::{ConnectInfo, Request, State};
use axum::http::{HeaderMap, HeaderValue, Method, header};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use protocol::api::LoginRequest;
use protocol::api::central::CentralMe;
use std::net::SocketAddr;
use webauth::{password, token};

pub const SESSION_COOKIE: &str = "nmt_central_session";
pub const CSRF_HEADER: &str = "x-csrf-token";
/// The paths that need no session, as the middleware sees them (inside `/api/v1`).
const OPEN_PATHS: [&str; 2] = ["/auth/login", "/health"];

fn session_token(headers: &HeaderMap) -> Option<&str> {
    headers
        .get_all(header::COOKIE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(';'))
        .filter_map(|c| c.trim().split_once('='))
        .find(|(k, _)| *k == SESSION_COOKIE)
        .map(|(_, v)| v)
        .filter(|v| v.len() == 64 && v.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// Resolves the cookie into an [`Actor`] (kept in the request's extensions) and refuses a
/// write without the session's CSRF token. The login and the health check need no session.
pub async fn resolve(State(state): State<HttpState>, mut req: Request, next: Next) -> Response {
    let path = req.uri().path().to_owned();
    let open = OPEN_PATHS.contains(&path.as_str());
    let actor = match session_token(req.headers()) {
        Some(t) => match people::session(&state.pool, &token::digest(t)).await {
            Ok(a) => a,
            Err(e) => return ApiError::from(e).into_response(),
        },
        None => None,
    };
    if !open {
        let Some(actor) = actor else {
            return ApiError::unauthenticated().into_response();
        };
        let safe = matches!(*req.method(), Method::GET | Method::HEAD | Method::OPTIONS);
        if !safe {
            let presented = req
                .headers()
                .get(CSRF_HEADER)
                .and_then(|v| v.to_str().ok())
                .unwrap_or("");
            if !token::constant_time_eq(presented, &actor.csrf_token) {
                return ApiError::csrf().into_response();
            }
        }
        req.extensions_mut().insert(actor);
    }
    next.run(req).await
}

fn actor_of(req_actor: Option<axum::Extension<Actor>>) -> ApiResult<Actor> {
    req_actor
        .map(|axum::Extension(a)| a)
        .ok_or_else(ApiError::unauthenticated)
}

/// The reader of a request that passed [`resolve`].
pub struct Reader(pub Actor);

impl<S: Send + Sync> axum::extract::FromRequestParts<S> for Reader {
    type Rejection = ApiError;

    async fn from_request_parts(
        parts: &mut axum::http::request::Parts,
        _: &S,
    ) -> Result<Self, Self::Rejection> {
        actor_of(
            parts
                .extensions
                .get::<Actor>()
                .cloned()
                .map(axum::Extension),
        )
        .map(Reader)
    }
}

fn me_of(actor: &Actor) -> CentralMe {
    CentralMe {
        id: actor.person_id,
        email: actor.email.clone(),
        name: actor.name.clone(),
        role: actor.role.as_str().to_owned(),
        csrf_token: actor.csrf_token.clone(),
    }
}

/// The body of a login, parsed at the edge: an e-mail address and 1–1024 bytes of password.
fn parse_login(body: &[u8]) -> ApiResult<LoginRequest> {
    let req: LoginRequest = serde_json::from_slice(body)
        .map_err(|e| ApiError::bad_request(format!("the body is not a login: {e}")))?;
    let email = req.email.trim().to_lowercase();
    let at = email.find('@');
    if email.len() > 254 || at.is_none_or(|i| i == 0 || i + 1 == email.len()) {
        return Err(ApiError::invalid("email", "give an e-mail address"));
    }
    if req.password.is_empty() || req.password.len() > 1024 {
        return Err(ApiError::invalid("password", "a password is 1–1024 bytes"));
    }
    Ok(LoginRequest {
        email,
        password: req.password,
    })
}

pub async fn login(
    State(state): State<HttpState>,
    ConnectInfo(client): ConnectInfo<SocketAddr>,
    headers: HeaderMap,
    body: Bytes,
) -> ApiResult<Response> {
    if !headers
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .is_some_and(|v| v.starts_with("application/json"))
    {
        return Err(ApiError::bad_request("send the login as application/json"));
    }
    let req = parse_login(&body)?;
    let keys = [
        format!("email:{}", req.email),
        format!("ip:{}", client.ip()),
    ];
    let attempt = state.limiter.begin(&keys).map_err(ApiError::too_many)?;
    let found = people::by_email(&state.pool, &req.email).await?;
    let stored = found
        .as_ref()
        .filter(|p| !p.disabled)
        .map(|p| p.password_hash.clone());
    let ok = password::verify(req.password, stored, state.hash)
        .await
        .map_err(ApiError::internal)?;
    let Some(person) = found.filter(|_| ok) else {
        tracing::info!(client = %client.ip(), "central: a login failed");
        return Err(ApiError::bad_credentials());
    };
    state.limiter.succeeded(&keys, attempt, Some(&keys[0]));
    let session = token::random_token();
    let csrf = token::random_token();
    people::open_session(
        &state.pool,
        person.id,
        &token::digest(&session),
        &csrf,
        &client.ip().to_string(),
    )
    .await?;
    let actor = Actor {
        person_id: person.id,
        email: req.email,
        name: person.name,
        role: person.role,
        csrf_token: csrf,
    };
    let secure = if state.secure_cookie { "; Secure" } else { "" };
    let cookie = format!(
        "{SESSION_COOKIE}={session}; HttpOnly; SameSite=Strict; Path=/; Max-Age={}{secure}",
        people::SESSION_LIFETIME.whole_seconds()
    );
    let mut r = Json(me_of(&actor)).into_response();
    r.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_str(&cookie).map_err(ApiError::internal)?,
    );
    Ok(r)
}

pub async fn logout(State(state): State<HttpState>, headers: HeaderMap) -> ApiResult<Response> {
    if let Some(t) = session_token(&headers) {
        people::end_session(&state.pool, &token::digest(t)).await?;
    }
    let mut r = axum::http::StatusCode::NO_CONTENT.into_response();
    r.headers_mut().insert(
        header::SET_COOKIE,
        HeaderValue::from_static(
            "nmt_central_session=; Max-Age=0; Path=/; HttpOnly; SameSite=Strict",
        ),
    );
    Ok(r)
}

pub async fn me(Reader(actor): Reader) -> Json<CentralMe> {
    Json(me_of(&actor))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_login_body_is_checked_field_by_field() {
        assert!(
            parse_login(b"{\"email\":\"A@b.org\",\"password\":\"x\"}")
                .is_ok_and(|r| r.email == "a@b.org")
        );
        for (body, field) in [
            (
                &b"{\"email\":\"nobody\",\"password\":\"x\"}"[..],
                Some("email"),
            ),
            (
                b"{\"email\":\"a@b.org\",\"password\":\"\"}",
                Some("password"),
            ),
            (b"not json", None),
        ] {
            assert_eq!(parse_login(body).unwrap_err().field(), field);
        }
        let long = format!(
            "{{\"email\":\"a@b.org\",\"password\":\"{}\"}}",
            "x".repeat(1025)
        );
        assert!(parse_login(long.as_bytes()).is_err());
    }

    #[test]
    fn only_a_well_formed_session_cookie_is_read() {
        let mut h = HeaderMap::new();
        let t = "ab".repeat(32);
        h.insert(
            header::COOKIE,
            HeaderValue::from_str(&format!("x=1; {SESSION_COOKIE}={t}")).unwrap(),
        );
        assert_eq!(session_token(&h), Some(t.as_str()));
        h.insert(
            header::COOKIE,
            HeaderValue::from_static("nmt_central_session=../../etc"),
        );
        assert_eq!(session_token(&h), None);
    }
}

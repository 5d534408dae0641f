//! Who is logged in, for every page: one [`Auth`] in the context, filled from
//! `GET /api/v1/auth/me` at start and by the login form, emptied by logout or by any 401.

use crate::api::{self, ApiError};
use leptos::prelude::*;
use leptos::task::spawn_local;
use protocol::api::{LOGIN_PATH, LOGOUT_PATH, LoginRequest, ME_PATH, Me};

#[derive(Debug, Clone, PartialEq)]
pub enum AuthState {
    /// The first `me` request is still out.
    Checking,
    LoggedOut,
    LoggedIn(Me),
}

#[derive(Debug, Clone, Copy)]
pub struct Auth {
    pub state: RwSignal<AuthState>,
}

impl Auth {
    /// Creates the app's auth state, puts it in the context and asks the server who we are.
    pub fn provide() -> Self {
        let auth = Auth {
            state: RwSignal::new(AuthState::Checking),
        };
        provide_context(auth);
        api::on_unauthorized(move || {
            api::set_csrf_token(None);
            auth.state.set(AuthState::LoggedOut);
        });
        spawn_local(async move {
            let state = match auth.fetch_me().await {
                Ok(me) => AuthState::LoggedIn(me),
                Err(_) => AuthState::LoggedOut,
            };
            auth.state.set(state);
        });
        auth
    }

    pub fn expect() -> Self {
        expect_context::<Auth>()
    }

    /// The logged-in user, tracked.
    pub fn user(&self) -> Option<Me> {
        match self.state.get() {
            AuthState::LoggedIn(me) => Some(me),
            _ => None,
        }
    }

    async fn fetch_me(&self) -> Result<Me, ApiError> {
        let me: Me = api::get(ME_PATH).await?;
        api::set_csrf_token(Some(me.csrf_token.clone()));
        Ok(me)
    }

    /// Logs in; on success the session cookie is set and the user is known.
    pub async fn login(&self, email: String, password: String) -> Result<(), ApiError> {
        let me: Me = api::post(LOGIN_PATH, &LoginRequest { email, password }).await?;
        api::set_csrf_token(Some(me.csrf_token));
        let me = self.fetch_me().await?;
        self.state.set(AuthState::LoggedIn(me));
        Ok(())
    }

    /// Ends the session on the server, then here whatever the server said: a failed logout
    /// must not leave the screen looking logged in.
    pub async fn logout(&self) -> Result<(), ApiError> {
        let result = api::post_empty::<serde_json::Value>(LOGOUT_PATH)
            .await
            .map(|_| ());
        api::set_csrf_token(None);
        self.state.set(AuthState::LoggedOut);
        result
    }
}

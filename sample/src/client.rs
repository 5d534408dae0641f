//! A signed-in user of the site's HTTP API: the session cookie in a jar, the CSRF token sent
//! on every write, and every answer read with a size limit and decoded into `protocol`'s
//! types (a refusal becomes an error that quotes the server's JSON).

use anyhow::{Context, bail};
use protocol::api::{LoginRequest, Me};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::time::Duration;

/// No answer of the API that this program reads is near this; a longer one is refused.
const MAX_BODY_BYTES: usize = 4 << 20;
/// How often a command to a trainer is tried before its refusal is the answer.
const TRAINER_TRIES: u32 = 5;

pub struct Client {
    http: reqwest::Client,
    base: String,
    csrf: String,
    pub me: Me,
}

/// The status and body of an answer.
pub struct Answer {
    pub status: u16,
    pub body: Vec<u8>,
}

impl Answer {
    fn text(&self) -> String {
        String::from_utf8_lossy(&self.body[..self.body.len().min(600)]).into_owned()
    }
}

fn http_client() -> anyhow::Result<reqwest::Client> {
    reqwest::Client::builder()
        .cookie_store(true)
        .timeout(Duration::from_secs(30))
        .build()
        .context("failed to make an HTTP client")
}

impl Client {
    /// A client that has not signed in (for accepting an invitation).
    pub fn login_free(base: &str) -> anyhow::Result<Client> {
        Ok(Client {
            http: http_client()?,
            base: base.trim_end_matches('/').to_owned(),
            csrf: String::new(),
            me: Me {
                id: 0,
                email: String::new(),
                name: String::new(),
                role: protocol::Role::Student,
                site: String::new(),
                site_id: 0,
                csrf_token: String::new(),
            },
        })
    }

    pub async fn login(base: &str, email: &str, password: &str) -> anyhow::Result<Client> {
        let http = http_client()?;
        let base = base.trim_end_matches('/').to_owned();
        let req = http
            .post(format!("{base}/api/v1/auth/login"))
            .json(&LoginRequest {
                email: email.to_owned(),
                password: password.to_owned(),
            });
        let answer = read(req)
            .await
            .with_context(|| format!("logging in as {email}"))?;
        if answer.status != 200 {
            bail!(
                "the server refused the login of {email} ({}): {}",
                answer.status,
                answer.text()
            );
        }
        let me: Me = serde_json::from_slice(&answer.body)
            .with_context(|| format!("decoding the login answer for {email}"))?;
        Ok(Client {
            http,
            base,
            csrf: me.csrf_token.clone(),
            me,
        })
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn get<T: DeserializeOwned>(&self, path: &str) -> anyhow::Result<T> {
        let answer = read(self.http.get(self.url(path))).await?;
        decode(path, answer, 200)
    }

    /// A write answered with `expect` and a body of type `T`.
    pub async fn post<B: Serialize, T: DeserializeOwned>(
        &self,
        path: &str,
        body: &B,
        expect: u16,
    ) -> anyhow::Result<T> {
        let answer = self.send(reqwest::Method::POST, path, body).await?;
        decode(path, answer, expect)
    }

    /// A write that drives a trainer (`next`): when the site says the trainer did not answer
    /// (503: it was busy, or its link was re-established just then), tried again after a
    /// second, as a person would press the button again; nothing is stored by a refused
    /// `next`, so a retry presents the same item.
    pub async fn post_to_trainer<B: Serialize, T: DeserializeOwned>(
        &self,
        path: &str,
        body: &B,
        expect: u16,
    ) -> anyhow::Result<T> {
        let mut tries = 0;
        loop {
            let answer = self.send(reqwest::Method::POST, path, body).await?;
            tries += 1;
            if answer.status == 503 && tries < TRAINER_TRIES {
                eprintln!(
                    "sample: the trainer did not answer ({}); trying again",
                    answer.text()
                );
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
            return decode(path, answer, expect);
        }
    }

    /// A write whose answer has no body the caller needs.
    pub async fn post_unit<B: Serialize>(
        &self,
        path: &str,
        body: &B,
        expect: u16,
    ) -> anyhow::Result<()> {
        let answer = self.send(reqwest::Method::POST, path, body).await?;
        check(path, &answer, expect)
    }

    pub async fn patch_unit<B: Serialize>(&self, path: &str, body: &B) -> anyhow::Result<()> {
        let answer = self.send(reqwest::Method::PATCH, path, body).await?;
        check(path, &answer, 200)
    }

    /// The raw answer of a write, for callers that tell refusals apart.
    pub async fn send<B: Serialize>(
        &self,
        method: reqwest::Method,
        path: &str,
        body: &B,
    ) -> anyhow::Result<Answer> {
        read(
            self.http
                .request(method, self.url(path))
                .header("X-CSRF-Token", &self.csrf)
                .json(body),
        )
        .await
        .with_context(|| format!("calling {path}"))
    }
}

async fn read(req: reqwest::RequestBuilder) -> anyhow::Result<Answer> {
    let mut res = req.send().await?;
    let status = res.status().as_u16();
    let mut body = Vec::new();
    while let Some(chunk) = res.chunk().await? {
        if body.len() + chunk.len() > MAX_BODY_BYTES {
            bail!("the answer is longer than {MAX_BODY_BYTES} bytes; refused");
        }
        body.extend_from_slice(&chunk);
    }
    Ok(Answer { status, body })
}

fn check(path: &str, answer: &Answer, expect: u16) -> anyhow::Result<()> {
    if answer.status != expect {
        bail!(
            "{path} answered {} (expected {expect}): {}",
            answer.status,
            answer.text()
        );
    }
    Ok(())
}

fn decode<T: DeserializeOwned>(path: &str, answer: Answer, expect: u16) -> anyhow::Result<T> {
    check(path, &answer, expect)?;
    serde_json::from_slice(&answer.body).with_context(|| format!("decoding the answer of {path}"))
}

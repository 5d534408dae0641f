-- The people who log in at central: researchers of multi-site studies and central's admins.
-- They are central's own accounts, made by an operator (`central person add`); no site's user
-- is ever copied here, and nothing links a person here to a participant's pseudonym.
CREATE TABLE people (
    id            bigserial   PRIMARY KEY,
    email         text        NOT NULL UNIQUE CHECK (email = lower(email) AND length(email) BETWEEN 3 AND 254),
    name          text        NOT NULL CHECK (length(name) BETWEEN 1 AND 200),
    role          text        NOT NULL CHECK (role IN ('researcher', 'admin')),
    -- argon2id PHC string.
    password_hash text        NOT NULL CHECK (password_hash LIKE '$argon2id$%'),
    created_at    timestamptz NOT NULL DEFAULT now(),
    disabled_at   timestamptz
);

-- Which studies a researcher reads (admins read all).
CREATE TABLE study_researchers (
    study_id  uuid   NOT NULL REFERENCES studies (id) ON DELETE CASCADE,
    person_id bigint NOT NULL REFERENCES people (id) ON DELETE CASCADE,
    PRIMARY KEY (study_id, person_id)
);

-- Server-side sessions. Only the SHA-256 of the cookie's token is kept, so a copy of the
-- database opens no session; the CSRF token is sent on every write and compared here.
CREATE TABLE web_sessions (
    token_sha256 text        PRIMARY KEY CHECK (token_sha256 ~ '^[0-9a-f]{64}$'),
    person_id    bigint      NOT NULL REFERENCES people (id) ON DELETE CASCADE,
    csrf_token   text        NOT NULL,
    created_at   timestamptz NOT NULL DEFAULT now(),
    last_seen_at timestamptz NOT NULL DEFAULT now(),
    expires_at   timestamptz NOT NULL
);
CREATE INDEX web_sessions_person ON web_sessions (person_id);

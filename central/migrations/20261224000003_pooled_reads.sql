-- The pooled test-item reports read one study's items of one protocol, counted per
-- (site, participant, condition, judgment), and the clonus report reads the induction items
-- per session and configuration in position order. Without these, each read scanned every
-- item of every study (2 000 000 at 20 sites × 100 000 trials).
CREATE INDEX test_items_scores ON test_items (study_id, protocol, site, pseudonym, condition, judgment);
CREATE INDEX test_items_sessions ON test_items (study_id, protocol, session_id, configuration, position)
    INCLUDE (trial_id, site, pseudonym, presented_at);

-- Pooled test-item reports read counts, not items. A report scores (participant, condition,
-- judgment) triples; at 20 sites × 100 000 trials the items are millions of rows, their
-- counts per study, protocol, site and participant tens of thousands. `item_counts` is kept by
-- the statement triggers below in the same transaction as every insert, update or delete of
-- `test_items` (central's one writer, a withdrawal's delete, a bulk load alike), so it can
-- never disagree with the items. An unanswered item counts under judgment '' (a stored
-- judgment is a condition id, never empty).
CREATE TABLE item_counts (
    study_id   uuid   NOT NULL,
    protocol   text   NOT NULL,
    site       text   NOT NULL,
    pseudonym  text   NOT NULL,
    condition  text   NOT NULL,
    judgment   text   NOT NULL,
    n          bigint NOT NULL CHECK (n >= 0),
    PRIMARY KEY (study_id, protocol, site, pseudonym, condition, judgment)
);

CREATE FUNCTION item_counts_add() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    INSERT INTO item_counts (study_id, protocol, site, pseudonym, condition, judgment, n)
    SELECT study_id, protocol, site, pseudonym, condition, COALESCE(judgment, ''), COUNT(*)
      FROM added WHERE protocol IS NOT NULL
     GROUP BY study_id, protocol, site, pseudonym, condition, COALESCE(judgment, '')
    ON CONFLICT (study_id, protocol, site, pseudonym, condition, judgment)
    DO UPDATE SET n = item_counts.n + EXCLUDED.n;
    RETURN NULL;
END $$;

CREATE FUNCTION item_counts_remove() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    UPDATE item_counts c SET n = c.n - r.n
      FROM (SELECT study_id, protocol, site, pseudonym, condition, COALESCE(judgment, '') AS judgment,
                   COUNT(*) AS n
              FROM removed WHERE protocol IS NOT NULL
             GROUP BY study_id, protocol, site, pseudonym, condition, COALESCE(judgment, '')) r
     WHERE c.study_id = r.study_id AND c.protocol = r.protocol AND c.site = r.site
       AND c.pseudonym = r.pseudonym AND c.condition = r.condition AND c.judgment = r.judgment;
    DELETE FROM item_counts WHERE n = 0;
    RETURN NULL;
END $$;

CREATE TRIGGER test_items_counted_insert AFTER INSERT ON test_items
    REFERENCING NEW TABLE AS added FOR EACH STATEMENT EXECUTE FUNCTION item_counts_add();
CREATE TRIGGER test_items_counted_delete AFTER DELETE ON test_items
    REFERENCING OLD TABLE AS removed FOR EACH STATEMENT EXECUTE FUNCTION item_counts_remove();
-- An update (none of central's writers makes one; an operator's fix might) is a removal of the
-- old rows and an addition of the new.
CREATE TRIGGER test_items_counted_update_old AFTER UPDATE ON test_items
    REFERENCING OLD TABLE AS removed FOR EACH STATEMENT EXECUTE FUNCTION item_counts_remove();
CREATE TRIGGER test_items_counted_update_new AFTER UPDATE ON test_items
    REFERENCING NEW TABLE AS added FOR EACH STATEMENT EXECUTE FUNCTION item_counts_add();

INSERT INTO item_counts (study_id, protocol, site, pseudonym, condition, judgment, n)
SELECT study_id, protocol, site, pseudonym, condition, COALESCE(judgment, ''), COUNT(*)
  FROM test_items WHERE protocol IS NOT NULL
 GROUP BY study_id, protocol, site, pseudonym, condition, COALESCE(judgment, '');

-- The clonus report reads the induction items per session and configuration in position
-- order, and a parameter-set filter still reads items: without this index each scanned every
-- item of every study.
CREATE INDEX test_items_sessions ON test_items (study_id, protocol, session_id, configuration, position)
    INCLUDE (trial_id, site, pseudonym, presented_at);
